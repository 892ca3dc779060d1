"""Camera view <-> pose in the ground-camera frame G (z up, camera looking along +y)."""
import numpy as np
import pytest

from gm_estimator.static_camera.view import camera_pose, rotation_from_view, view_from_rotation


@pytest.mark.parametrize("pitch,roll", [(0.0, 0.0), (30.0, -5.0), (-12.0, 7.5), (64.0, 2.0)])
def test_view_round_trip(pitch, roll):
    p, r = view_from_rotation(rotation_from_view(pitch, roll))
    assert p == pytest.approx(pitch, abs=1e-9) and r == pytest.approx(roll, abs=1e-9)


def test_positive_pitch_looks_down_along_plus_y():
    T = camera_pose(20.0, 0.0, 2.0)
    R, c = T[:3, :3], T[:3, 3]
    assert np.allclose(c, [0, 0, 2.0])
    fwd = R[:, 2]  # optical axis in world
    assert fwd[1] > 0 and fwd[2] < 0 and abs(fwd[0]) < 1e-12
    assert np.allclose(R.T @ R, np.eye(3)) and np.linalg.det(R) == pytest.approx(1.0)
    assert R[2, 1] < 0  # image down (camera +y) points down in the world


def test_torch_rotation_matches_numpy():
    import torch

    from gm_estimator.static_camera.model import rotation_from_view_t
    for p, r in [(0.0, 0.0), (33.0, -6.0), (-14.0, 7.9)]:
        Rt = rotation_from_view_t(torch.tensor(p, dtype=torch.float64), torch.tensor(r, dtype=torch.float64))
        assert np.allclose(Rt.numpy(), rotation_from_view(p, r), atol=1e-12)
