"""The camera-height term (estimator/losses.py ``camera_level_loss``): a handheld or robot camera keeps
its height, which fixes the tilt gauge that reprojection leaves free (camera and body tilted together)."""
import math

import torch

from gm_estimator.estimator import losses as L

T = 60
LAG = 15
FPS = 30.0


def _path(z: torch.Tensor) -> torch.Tensor:
    """(T, 3) camera centres walking along +x at 1.2 m/s with heights z (T,)."""
    x = torch.arange(T, dtype=torch.float32) * (1.2 / FPS)
    return torch.stack([x, torch.zeros(T), z], -1)


def test_a_level_path_with_the_carriers_bob_costs_nothing():
    """The bob of a walking carrier (one period per step, ~ the lag) cancels in the lagged difference."""
    bob = 0.02 * torch.sin(2 * math.pi * torch.arange(T) / LAG)
    assert float(L.camera_level_loss(_path(1.5 + bob), LAG, FPS)) < 1e-8


def test_a_sinking_path_costs_its_vertical_speed_squared():
    sink = 1.5 - 0.1 * torch.arange(T) / FPS  # 0.1 m/s down
    assert math.isclose(float(L.camera_level_loss(_path(sink), LAG, FPS)), 0.01, rel_tol=1e-4)


def test_its_gradient_lifts_a_sinking_end_of_the_path():
    z = (1.5 - 0.1 * torch.arange(T) / FPS).requires_grad_(True)
    L.camera_level_loss(_path(z), LAG, FPS).backward()
    assert z.grad[-1] < 0 < z.grad[0]  # descent raises the end and lowers the start


def test_a_window_shorter_than_the_lag_has_no_term():
    assert float(L.camera_level_loss(_path(torch.linspace(0, 1, T))[:LAG], LAG, FPS)) == 0.0
