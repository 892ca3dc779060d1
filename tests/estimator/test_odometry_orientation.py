"""The odometry orientation term: the camera's rotation relative to the window's first frame against odometry's
chained (wide-baseline) rotations, which a slow pitch drift cannot dodge the way it dodges the per-pair bias."""
import numpy as np
import pytest
import torch

from gm_estimator.body.rotations import axis_angle_to_matrix
from gm_estimator.estimator import losses as L
from gm_estimator.estimator.camera import relative_motion
from gm_estimator.estimator.observations import OdometryDelta
from gm_estimator.estimator.window import WindowOdometry

T = 12


def _camera_path(pitch_per_frame_deg: float) -> torch.Tensor:
    """(T, 3, 3) R_wc of a camera pitching at a constant rate (about its own x axis)."""
    a = torch.tensor([[np.radians(pitch_per_frame_deg) * k, 0.0, 0.0] for k in range(T)], dtype=torch.float32)
    return axis_angle_to_matrix(a)


def _odometry_of(R_wc: torch.Tensor, invalid=()) -> WindowOdometry:
    R_ba, _ = relative_motion(R_wc, torch.zeros(T, 3))
    deltas = [OdometryDelta(k, k + 1, R_ba[k].numpy(), np.zeros(3), k not in invalid, False) for k in range(T - 1)]
    return WindowOdometry.from_deltas(list(range(T)), deltas)


def test_chain_restarts_after_an_invalid_pair():
    ref, chained, mask = _odometry_of(_camera_path(0.5), invalid=(4,)).chained_orientations()
    assert ref.tolist() == [0] * 5 + [5] * 7
    assert mask.tolist() == [False] + [True] * 4 + [False] + [True] * 6
    assert torch.allclose(chained[0], torch.eye(3)) and torch.allclose(chained[5], torch.eye(3))


def test_the_odometry_path_itself_costs_nothing():
    R_wc = _camera_path(0.5)
    assert float(L.odometry_orientation_loss(R_wc, *_odometry_of(R_wc, invalid=(6,)).chained_orientations())) < 1e-10


def test_a_pitch_drift_costs_its_accumulated_angle():
    """Against an odometry that saw no rotation, a drift of r per frame costs the mean over frames k >= 1 of
    |R(k r) - I|_F^2 = 8 sin^2(k r / 2): it grows with the accumulated angle (four times for twice the rate),
    while the per-pair bias only doubles."""
    odo = _odometry_of(_camera_path(0.0))
    chain, pair = [], []
    for rate in (0.05, 0.1):
        R = _camera_path(rate)
        chain.append(float(L.odometry_orientation_loss(R, *odo.chained_orientations())))
        pair.append(float(L.odometry_bias_loss(R, torch.zeros(T, 3), odo.rotation, odo.translation, odo.rot_valid,
                                               odo.trans_known, 2.0)))
    k = np.arange(1, T)
    assert chain[0] == pytest.approx(np.mean(8 * np.sin(k * np.radians(0.05) / 2) ** 2), rel=1e-3)
    assert chain[1] / chain[0] == pytest.approx(4.0, rel=1e-2) and pair[1] / pair[0] == pytest.approx(2.0, rel=1e-2)
