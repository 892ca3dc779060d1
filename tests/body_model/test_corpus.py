"""gm-data build: folder of BVH -> corpus npz + manifest; broken clips skipped with a reason."""
import json

import numpy as np

from gm_estimator.data.corpus import load_corpus, main


def test_build_small_corpus_skips_broken(mocap, tmp_path, capsys):
    src = tmp_path / "bvh"
    for rel in ("cmu-mb_chrystianosaraujo-motion-viewer/07/07_01.bvh", "cmu-daz_CeciliaZ030-PFNN-Project/36/36_28.bvh"):
        d = src / rel.split("/")[1]
        d.mkdir(parents=True, exist_ok=True)
        (d / rel.split("/")[2]).symlink_to(mocap / rel)  # link, never copy the data
    (src / "broken").mkdir()
    (src / "broken" / "bad.bvh").write_text("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0\n")
    out = tmp_path / "corpus.npz"
    assert main(["build", "--bvh", str(src), "--out", str(out), "--val-subjects", "36", "--no-progress"]) == 0
    man = json.loads(out.with_suffix(".json").read_text())
    assert man["all"]["clips"] == 2 and man["val"]["subjects"] == ["36"] and man["train"]["subjects"] == ["07"]
    assert len(man["skipped"]) == 1 and "bad.bvh" in man["skipped"][0]["reason"]
    terrain = next(c for c in man["clips"] if c["name"] == "36_28")
    assert terrain["multi_level"]  # steps between ground and raised blocks
    printed = capsys.readouterr().out
    assert "2 clips" in printed and "skipped 1" in printed
    val = load_corpus(out, "val")
    assert [m.name for m in val] == ["36_28"] and val[0].local_rot.shape[1:] == (24, 3, 3)
    assert np.isfinite(val[0].joints).all()
