"""Training data for the motion cVAE: clips -> egocentric features, contact and step-plane labels.

Sources (``load_clips``):

* a directory of BVH files (the shared CMU mocap): every clip is retargeted onto the skeleton with
  ``body.retarget.retarget_bvh`` and cached as one ``.pt`` file under ``/tmp/gm_corpus/`` (never in
  the repo);
* a ``gm-data build`` corpus npz (preferred: its train/val split is used), a single ``Motion`` npz or a
  folder of them;
* ``procedural`` (or ``procedural:N``): N walking / box-step clips from ``body.procedural`` (tests).

Split: the corpus' own split when it has one (``gm-data``: val subjects 07 and 36), otherwise by
**subject** (``VAL_SUBJECTS``), so no take of a validation performer is seen in training;
augmented copies (mirror, speed) are made of training clips only.

Per clip we keep (frames 1..T-1 of a T-frame clip, i.e. the egocentric frames of 5.4.1):
``feat`` (T-1, F) float32 egocentric features (egocentric.to_features, F = 289), ``contact``
(T-1, 2) {0,1}, ``plane`` (T-1,) {0,1} step-plane label S_t (contacts.detect_contacts), plus the
absolute pose of every frame (root_rot, root_trans, local_rot) so that any frame can serve as the
``InitialState`` of a rollout, and ``beta``.

``fixed_ground`` variant (``add_features(c, fixed_ground=True)``, ``gm-train-cvae --fixed-ground``; HuMoR /
thesis chapter 3, no z-traversal): the z slot of ``trans_vel`` is the *absolute* root height. Absolute
heights are only comparable across clips if every clip has its ground at the same z, and the mocap
clips do not (the foot joints of the corpus touch down anywhere between -4 cm and +10 cm, one clip starts
on a 1.4 m platform). So each clip is first translated vertically so that its **ground level at the
start** is z = 0 (docs/CONVENTIONS.md: the ground of a flat scene is z = 0), see :func:`ground_level`:
the lowest foot-joint contact height among the contacts that begin in the first ``GROUND_WINDOW_S``
seconds, minus ``procedural.SOLE_BELOW_FOOT`` (the foot joint's height above the sole of a planted foot).
``root_trans`` and ``joints`` of the clip are shifted by the same amount (so the initial states of
rollouts agree with the features), the original level is kept in ``meta["ground_z"]``. The root height
in the features is therefore "pelvis above the ground the clip starts on": a clip that climbs stairs
ends with larger heights, a user of the model must put the ground under frame 0 at z = 0.
Contact and step-plane labels are unaffected (they depend on speeds and height differences only).
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Sequence

import numpy as np
import torch

from ..body import egocentric as ego
from ..body.contacts import detect_contacts
from ..body.motion import Motion
from ..body.topology import MIRROR_PAIRS, NUM_JOINTS

FPS = 30.0
CACHE_DIR = Path("/tmp/gm_corpus")
VAL_SUBJECTS: tuple[str, ...] = ("03", "07", "38")
"""Held-out CMU subjects (~94 s): 03 walks on uneven terrain (step planes), 07 walks (straight,
turning, slow/brisk), 38 walks and runs in a circle. Together they cover every locomotion mode of
the training set, roughly 8 % of the corpus."""

SPEED_FACTORS: tuple[float, ...] = (0.85, 1.15)
"""Speed augmentation: playback x0.85 and x1.15 (resampled), i.e. +-15 %, within the natural
variation of a subject's own cadence, so the copies stay plausible human motion."""

MIN_CLIP_FRAMES = 8

GROUND_WINDOW_S = 1.0
"""fixed_ground: contacts starting within this many seconds of frame 0 define the clip's ground level."""
GROUND_STANCE_FRAMES = 5
"""fixed_ground: a contact's height = mean foot-joint z over its first frames (up to this many), which
is less sensitive to the touch-down frame than the single onset frame."""


def _mirror_perm() -> list[int]:
    perm = list(range(NUM_JOINTS))
    for a, b in MIRROR_PAIRS:
        perm[a], perm[b] = b, a
    return perm


MIRROR_PERM = _mirror_perm()
_M = torch.diag(torch.tensor([-1.0, 1.0, 1.0], dtype=torch.float64))


@dataclass
class Clip:
    """One clip at 30 fps in float32 tensors (see module docstring for shapes)."""

    name: str
    subject: str
    beta: torch.Tensor          # (K,)
    local_rot: torch.Tensor     # (T, 24, 3, 3), [.., 0] = root orientation in world
    root_trans: torch.Tensor    # (T, 3) m
    joints: torch.Tensor        # (T, 24, 3) m
    feat: torch.Tensor = None   # (T-1, F)
    contact: torch.Tensor = None  # (T-1, 2)
    plane: torch.Tensor = None  # (T-1,)
    augment: str = ""           # "", "mirror", "speed0.85", "mirror+speed1.15", ...
    meta: dict = field(default_factory=dict)

    @property
    def num_frames(self) -> int:
        return int(self.local_rot.shape[0])


# ------------------------------------------------------------------------------------- loading
def _from_motion(m: Motion) -> Clip:
    return Clip(m.name, m.subject, torch.as_tensor(m.beta, dtype=torch.float32),
                torch.as_tensor(m.local_rot, dtype=torch.float32), torch.as_tensor(m.root_trans, dtype=torch.float32),
                torch.as_tensor(m.joints, dtype=torch.float32), meta=dict(m.meta))


def _bvh_clips(folder: Path, progress: bool = True) -> list[Clip]:
    from ..body.retarget import retarget_bvh
    files = sorted(folder.rglob("*.bvh"))
    key = hashlib.sha1("".join(str(f) + str(f.stat().st_size) for f in files).encode()).hexdigest()[:12]
    cache = CACHE_DIR / f"cvae_bvh_{key}.pt"
    if cache.exists():
        return [Clip(**d) for d in torch.load(cache, weights_only=False)]
    out = []
    for f in files:
        try:
            m, _ = retarget_bvh(f, fps=FPS)
        except Exception as e:  # unreadable/unsupported clip: skip it, say so
            print(f"skip {f.name}: {e}")
            continue
        if m.num_frames >= MIN_CLIP_FRAMES:
            out.append(_from_motion(m))
    CACHE_DIR.mkdir(parents=True, exist_ok=True)
    torch.save([c.__dict__ for c in out], cache)
    return out


def _procedural_clips(n: int) -> list[Clip]:
    from ..body import procedural as pr
    out = []
    for i in range(n):
        if i % 3 == 2:
            pc = pr.box_step(step_height=0.15 + 0.05 * (i % 2), duration=6.0, seed=i)
        else:
            pc = pr.walk(duration=4.0, speed=0.9 + 0.1 * (i % 4), turn_rate=0.3 * ((i % 5) - 2), seed=i, stop=0.5)
        c = _from_motion(pc.to_motion(name=f"proc_{i:02d}"))
        c.subject = "val" if i % 4 == 3 else "proc"
        out.append(c)
    return out


def load_clips(source: str | Path, progress: bool = True) -> list[Clip]:
    """Raw clips (no features) from a BVH folder, a folder / file of Motion npz, or ``procedural[:N]``."""
    s = str(source)
    if s.startswith("procedural"):
        return _procedural_clips(int(s.split(":")[1]) if ":" in s else 8)
    p = Path(s)
    if p.is_dir():
        if any(p.rglob("*.bvh")):
            return _bvh_clips(p, progress)
        return [_from_motion(Motion.load(f)) for f in sorted(p.rglob("*.npz"))]
    if p.suffix == ".npz":
        with np.load(p, allow_pickle=False) as z:
            is_corpus = "clip_start" in z.files
        if is_corpus:  # gm-data build output: all clips + their train/val split (meta["split"])
            from ..data.corpus import load_corpus
            return [_from_motion(m) for m in load_corpus(p)]
        return [_from_motion(Motion.load(p))]
    if p.suffix == ".pt":
        return [Clip(**d) if isinstance(d, dict) else d for d in torch.load(p, weights_only=False)]
    raise FileNotFoundError(f"no motion data at {source}")


def split_clips(clips: Sequence[Clip], val_subjects: Sequence[str] = VAL_SUBJECTS) -> tuple[list[Clip], list[Clip]]:
    """(train, val) by subject; falls back to the clip's meta 'split' when it has one (gm-data corpus)."""
    tr, va = [], []
    for c in clips:
        split = c.meta.get("split")
        is_val = (split == "val") if split in ("train", "val") else (c.subject in val_subjects or c.subject == "val")
        (va if is_val else tr).append(c)
    return tr, va


# ---------------------------------------------------------------------------------- augmentation
def mirror(c: Clip) -> Clip:
    """Left/right mirror image: reflect world x (x -> -x), swap left/right joints.

    Global rotations G' = M G M (M = diag(-1, 1, 1), det +1 after the double reflection), so local
    rotations become M L_{sigma(j)} M with sigma the left/right permutation (the parent of sigma(j) is
    sigma(parent(j))). Positions are mirrored directly (p' = M p, swapped), which is exact for the
    joints; the bone offsets of an asymmetric beta are not mirrored (mm-level, only in the FK loss).
    """
    M = _M.to(c.local_rot.dtype)
    L = M @ c.local_rot[:, MIRROR_PERM] @ M
    j = c.joints[:, MIRROR_PERM] * M.diagonal()
    t = c.root_trans * M.diagonal()
    return Clip(c.name, c.subject, c.beta.clone(), L, t, j, augment=(c.augment + "+mirror").lstrip("+"), meta=c.meta)


def change_speed(c: Clip, factor: float, skeleton=None) -> Clip:
    """Play ``factor`` times faster: resample at source times k * factor / fps (slerp / linear), FK joints."""
    from ..body.retarget import resample_linear, resample_rotations
    from ..body.skeleton import SkeletonModel
    src, dst = FPS, FPS / factor
    L = resample_rotations(c.local_rot.double(), src, dst).float()
    t = resample_linear(c.root_trans.double(), src, dst).float()
    sk = skeleton or SkeletonModel()
    with torch.no_grad():
        j, _ = sk.forward_kinematics(c.beta[None].to(sk.mean_offsets), L[None], t[None])
    return Clip(c.name, c.subject, c.beta.clone(), L, t, j[0].float(),
                augment=(c.augment + f"+speed{factor:g}").lstrip("+"), meta=c.meta)


def augment(clips: Sequence[Clip], mirror_: bool = True, speeds: Sequence[float] = SPEED_FACTORS) -> list[Clip]:
    """Originals + mirrored + speed-changed copies (of originals and mirrors). Train clips only!"""
    from ..body.skeleton import SkeletonModel
    sk = SkeletonModel()
    base = list(clips) + ([mirror(c) for c in clips] if mirror_ else [])
    out = list(base)
    for c in base:
        for f in speeds:
            out.append(change_speed(c, f, sk))
    return out


# ------------------------------------------------------------------------------------- features
def ground_level(joints, fps: float = FPS, labels=None) -> float:
    """Ground level (m, world z) under the start of a clip, for the fixed_ground features.

    = min over the foot contacts that begin in the first ``GROUND_WINDOW_S`` s of their height (mean
    foot-joint z over the first ``GROUND_STANCE_FRAMES`` frames of the contact), minus
    ``SOLE_BELOW_FOOT``. Fallbacks: no contact begins in that window -> the first contact of the clip;
    no contact at all -> the lowest foot-joint z of the clip (minus ``SOLE_BELOW_FOOT``).

    joints (T, 24, 3) m (tensor or array); labels: ``detect_contacts`` of these joints (optional).
    """
    from ..body.contacts import event_heights
    from ..body.procedural import SOLE_BELOW_FOOT
    from ..body.topology import FOOT_JOINTS
    j = joints.detach().cpu().double().numpy() if isinstance(joints, torch.Tensor) else np.asarray(joints, np.float64)
    lab = labels if labels is not None else detect_contacts(j, fps=fps)
    ev = list(lab.events)
    if ev:
        early = [e for e in ev if e[0] < GROUND_WINDOW_S * fps] or ev[:1]
        h = event_heights(j, early, lab.in_contact, GROUND_STANCE_FRAMES)
        g = float(h.min())
    else:
        g = float(j[:, list(FOOT_JOINTS), 2].min())
    return g - SOLE_BELOW_FOOT


def add_features(c: Clip, fixed_ground: bool = False) -> Clip:
    """Fill ``feat``, ``contact``, ``plane`` of a clip (frames 1..T-1).

    fixed_ground: HuMoR variant -- first shift the clip vertically so that its ground level
    (:func:`ground_level`) is z = 0 (``root_trans`` and ``joints`` change, ``meta["ground_z"]`` keeps the
    shift), then compute the features with the absolute root height in the z slot of ``trans_vel``.
    """
    if fixed_ground:
        lab = detect_contacts(c.joints.numpy(), fps=FPS)
        g = ground_level(c.joints, FPS, lab)
        dz = torch.tensor([0.0, 0.0, g], dtype=c.root_trans.dtype)
        c.root_trans = c.root_trans - dz
        c.joints = c.joints - dz.to(c.joints.dtype)
        c.meta = {**c.meta, "ground_z": float(c.meta.get("ground_z", 0.0)) + g}  # meta may be shared: copy
        e = ego.egocentrize(c.local_rot[:, 0], c.root_trans, c.local_rot, c.joints, fps=FPS, fixed_ground=True)
        c.feat = ego.to_features(e).float()
        return _add_labels(c, lab)
    e = ego.egocentrize(c.local_rot[:, 0], c.root_trans, c.local_rot, c.joints, fps=FPS)
    c.feat = ego.to_features(e).float()
    lab = detect_contacts(c.joints.numpy(), fps=FPS)
    return _add_labels(c, lab)


def _add_labels(c: Clip, lab) -> Clip:
    # Contact of egocentric frame t = "foot static between frames t-1 and t" (detect_contacts uses the
    # forward difference t -> t+1, so that is its entry t-1). Then the label matches the joint velocity
    # inside x_t, and the estimator's skating term pairs it with the displacement t-1 -> t.
    c.contact = torch.as_tensor(lab.in_contact[:-1], dtype=torch.float32)
    c.plane = torch.as_tensor(lab.step_plane[1:], dtype=torch.float32)
    return c


def prepare(source: str | Path, augment_train: bool = True, val_subjects: Sequence[str] = VAL_SUBJECTS,
            fixed_ground: bool = False):
    """Load, split, augment (train only) and featurise. Returns (train_clips, val_clips).

    fixed_ground: features of the HuMoR variant, each clip shifted to its own ground level
    (:func:`add_features`; augmented copies get theirs computed from their own joints)."""
    clips = load_clips(source)
    tr, va = split_clips(clips, val_subjects)
    if augment_train:
        tr = augment(tr)
    return [add_features(c, fixed_ground) for c in tr if c.num_frames >= MIN_CLIP_FRAMES], \
           [add_features(c, fixed_ground) for c in va if c.num_frames >= MIN_CLIP_FRAMES]


# ---------------------------------------------------------------------------------------- windows
class WindowSampler:
    """Random windows of ``length`` egocentric frames (plus the conditioning frame before them).

    A window starting at egocentric index s holds feat[s : s + length + 1]: x_0 = feat[s] conditions,
    the model predicts the following ``length`` frames. Clips are drawn proportional to their
    number of windows, so every frame is equally likely.
    """

    def __init__(self, clips: Sequence[Clip], length: int, seed: int = 0):
        self.clips = [c for c in clips if c.feat.shape[0] >= length + 1]
        self.length = length
        n = np.array([c.feat.shape[0] - length for c in self.clips], dtype=np.float64)
        self.p = n / n.sum()
        self.rng = np.random.default_rng(seed)

    @property
    def num_frames(self) -> int:
        return int(sum(c.feat.shape[0] for c in self.clips))

    def sample(self, batch: int) -> dict:
        idx = self.rng.choice(len(self.clips), size=batch, p=self.p)
        out = {k: [] for k in ("feat", "contact", "plane", "beta")}
        for i in idx:
            c = self.clips[i]
            s = int(self.rng.integers(0, c.feat.shape[0] - self.length))
            sl = slice(s, s + self.length + 1)
            out["feat"].append(c.feat[sl])
            out["contact"].append(c.contact[sl])
            out["plane"].append(c.plane[sl])
            out["beta"].append(c.beta)
        return {k: torch.stack(v) for k, v in out.items()}

    def sequential(self, batch: int, stride: Optional[int] = None):
        """Deterministic non-overlapping windows over all clips (validation), in batches."""
        stride = stride or self.length
        items = []
        for c in self.clips:
            for s in range(0, c.feat.shape[0] - self.length, stride):
                items.append((c, s))
        for b in range(0, len(items), batch):
            chunk = items[b:b + batch]
            sl = [slice(s, s + self.length + 1) for _, s in chunk]
            yield {"feat": torch.stack([c.feat[x] for (c, _), x in zip(chunk, sl)]),
                   "contact": torch.stack([c.contact[x] for (c, _), x in zip(chunk, sl)]),
                   "plane": torch.stack([c.plane[x] for (c, _), x in zip(chunk, sl)]),
                   "beta": torch.stack([c.beta for c, _ in chunk])}


def clip_list(clips: Sequence[Clip]) -> list[str]:
    """Names (subject/clip) of the un-augmented clips, for the model card."""
    return sorted({f"{c.subject}/{c.name}" for c in clips if not c.augment})


def describe(train: Sequence[Clip], val: Sequence[Clip]) -> dict:
    return {"train_clips": clip_list(train), "val_clips": clip_list(val),
            "train_frames_with_aug": int(sum(c.num_frames for c in train)),
            "train_frames_orig": int(sum(c.num_frames for c in train if not c.augment)),
            "val_frames": int(sum(c.num_frames for c in val))}


if __name__ == "__main__":  # quick check: python -m gm_estimator.cvae.data DIR
    import sys
    tr, va = prepare(sys.argv[1])
    print(json.dumps({k: v if isinstance(v, int) else len(v) for k, v in describe(tr, va).items()}))
