"""A three-clip corpus file of procedural walks (two train subjects, one val subject) for training commands."""
from gm_estimator.body import procedural
from gm_estimator.data.corpus import write_corpus


def write_tiny_corpus(path) -> None:
    """Writes the corpus npz at ``path``: subjects 80 and 81 train, 82 validates (4 s walks each)."""
    motions, splits = [], []
    for i, (subject, split) in enumerate((("80", "train"), ("81", "train"), ("82", "val"))):
        m = procedural.walk(duration=4.0, speed=1.0 + 0.2 * i, turn_rate=0.2 * i, seed=i).to_motion(name=f"{subject}_01")
        m.subject = subject
        motions.append(m)
        splits.append(split)
    write_corpus(path, motions, splits)
