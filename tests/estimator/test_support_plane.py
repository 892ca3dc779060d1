"""The piecewise-flat ground term on the support height (estimator/losses.py; complements L_S of
thesis 5.4.2, eq. 5.13, where the step-plane labels are unreliable)."""
import pytest
import torch

from gm_estimator.body.topology import FOOT_JOINTS
from gm_estimator.estimator import losses as L

T = 60
LAG = 15
SCALE = 0.03


def _walk(support_z: torch.Tensor) -> torch.Tensor:
    """(T, 24, 3) joints whose lower foot is at support_z (T,) and whose other foot swings above it."""
    j = torch.zeros(T, 24, 3)
    j[:, :, 2] = 0.9 + support_z[:, None]
    phase = torch.arange(T) % 30 < 15  # the feet alternate every half step cycle
    j[:, FOOT_JOINTS[0], 2] = support_z + torch.where(phase, 0.0, 0.12)
    j[:, FOOT_JOINTS[1], 2] = support_z + torch.where(phase, 0.12, 0.0)
    return j


def test_support_height_is_the_lower_foot():
    z = torch.linspace(0.0, 0.1, T)
    h = L.support_height(_walk(z))
    assert torch.allclose(h, z, atol=0.002)


def test_flat_ground_costs_nothing_and_a_slow_drift_is_penalised():
    flat = L.support_plane_loss(_walk(torch.zeros(T)), LAG, SCALE)
    drift = L.support_plane_loss(_walk(torch.linspace(0.0, 0.2, T)), LAG, SCALE)  # a 5 cm rise per step
    assert float(flat) < 1e-6
    assert float(drift) > 0.3


def test_a_real_step_costs_a_bounded_amount_and_drift_pulls_harder_per_metre():
    """A 20 cm step saturates the Geman-McClure kernel: the cost per frame pair is below 1 and its gradient
    at the step is far weaker than that of a small drift of the same frames."""
    step_z = torch.where(torch.arange(T) < T // 2, 0.0, 0.2).requires_grad_(True)
    step = L.support_plane_loss(_walk(step_z), LAG, SCALE)
    assert 0.0 < step.item() <= 1.0
    step.backward()
    small_z = torch.where(torch.arange(T) < T // 2, 0.0, 0.02).requires_grad_(True)
    L.support_plane_loss(_walk(small_z), LAG, SCALE).backward()
    assert step_z.grad.abs().max() < 0.5 * small_z.grad.abs().max()


def test_a_window_shorter_than_the_lag_has_no_term():
    assert float(L.support_plane_loss(_walk(torch.zeros(T))[:LAG], LAG, SCALE)) == 0.0


def test_the_welsch_kernel_leaves_a_step_alone_and_still_pulls_a_drift():
    """With support_kernel "welsch", a 17 cm step (the dev box height) gets next to no pull, where
    Geman-McClure still pulls it flat at more than 1/50 of its pull on a 5 cm-per-step drift."""
    def grads(kernel):
        step_z = torch.where(torch.arange(T) < T // 2, 0.0, 0.17).requires_grad_(True)
        L.support_plane_loss(_walk(step_z), LAG, SCALE, kernel).backward()
        drift_z = torch.linspace(0.0, 0.2, T).requires_grad_(True)
        drift = L.support_plane_loss(_walk(drift_z), LAG, SCALE, kernel)
        drift.backward()
        return step_z.grad.abs().max().item(), drift_z.grad.abs().max().item(), drift.item()

    gm_step, gm_drift, _ = grads("geman_mcclure")
    w_step, w_drift, w_cost = grads("welsch")
    assert gm_step > gm_drift / 50
    assert w_step < 1e-4 * w_drift
    assert w_cost > 0.3 and w_drift > 0.1


def test_an_unknown_support_kernel_is_refused():
    with pytest.raises(ValueError, match="welsch"):
        L.support_plane_loss(_walk(torch.zeros(T)), LAG, SCALE, "huber")
