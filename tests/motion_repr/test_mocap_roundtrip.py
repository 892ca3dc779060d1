"""Phi'(Phi(x)) == x on a real retargeted CMU clip (thesis 5.4.1); skipped without data/retarget."""
import importlib.util

import pytest
import torch

from tests.conftest import mocap_dir

CLIP = "cmu-mb_chrystianosaraujo-motion-viewer/03/03_01.bvh"  # walk on uneven terrain, 3.6 s


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_round_trip_real_clip(dtype):
    d = mocap_dir()
    if d is None or not (d / CLIP).is_file() or importlib.util.find_spec("gm_estimator.body.retarget") is None:
        pytest.skip("no mocap data or no body/retarget.py")
    from gm_estimator.body import egocentric as E
    from gm_estimator.body.retarget import retarget_bvh
    m, _ = retarget_bvh(d / CLIP)
    lr = torch.as_tensor(m.local_rot, dtype=dtype)
    t = torch.as_tensor(m.root_trans, dtype=dtype)
    ego = E.egocentrize(lr[:, 0], t, lr[:, 1:], torch.as_tensor(m.joints, dtype=dtype), fps=m.fps)
    R2, t2, l2 = E.deegocentrize(ego.initial, E.from_features(E.to_features(ego), m.fps))
    assert (t2 - t).abs().max() < 1e-4
    assert (R2 - lr[:, 0]).abs().max() < 1e-5  # stored float32 rotations are re-orthonormalised
    assert (l2 - lr[:, 1:]).abs().max() < 1e-5
