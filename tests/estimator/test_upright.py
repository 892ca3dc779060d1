"""The upright term that fixes the world's tilt gauge (losses.upright_loss; config w_upright, upright_axis,
upright_lean_deg)."""
import math

import pytest
import torch

from gm_estimator.body.topology import JOINT_INDEX
from gm_estimator.estimator import losses as L
from gm_estimator.estimator.config import EstimatorConfig

J = JOINT_INDEX
T = 12


def _body(trunk_lean_deg: float, body_lean_deg: float, facing_deg: float = 0.0) -> torch.Tensor:
    """(T, 24, 3) joints, metres, world z up: ankles on the ground, the neck 1.5 m from the ankles' midpoint
    leaning forward by ``body_lean_deg``, the trunk (pelvis -> neck, 0.5 m) leaning forward by
    ``trunk_lean_deg``; the body faces ``facing_deg`` from +x (its left hip towards +y at 0)."""
    yaw = math.radians(facing_deg)
    fwd = torch.tensor([math.cos(yaw), math.sin(yaw), 0.0])
    left = torch.tensor([-math.sin(yaw), math.cos(yaw), 0.0])
    up = torch.tensor([0.0, 0.0, 1.0])
    lean = lambda deg: math.cos(math.radians(deg)) * up + math.sin(math.radians(deg)) * fwd  # noqa: E731
    j = torch.zeros(T, 24, 3)
    j[:, J["left_ankle"]], j[:, J["right_ankle"]] = 0.1 * left, -0.1 * left
    j[:, J["neck"]] = 1.5 * lean(body_lean_deg)
    j[:, J["pelvis"]] = j[:, J["neck"]] - 0.5 * lean(trunk_lean_deg)
    j[:, J["left_hip"]], j[:, J["right_hip"]] = j[:, J["pelvis"]] + 0.1 * left, j[:, J["pelvis"]] - 0.1 * left
    return j


def test_trunk_axis_penalises_a_leaning_trunk_by_its_squared_sine():
    loss = L.upright_loss(_body(6.0, 0.0), "trunk")
    assert float(loss) == pytest.approx(math.sin(math.radians(6.0)) ** 2, rel=1e-4)


def test_ankles_neck_axis_leaves_the_trunk_lean_free():
    """A person bent forward at the hips with the neck over the ankles stands upright as a whole."""
    assert float(L.upright_loss(_body(12.0, 0.0), "ankles_neck")) < 1e-10
    assert float(L.upright_loss(_body(0.0, 4.0), "ankles_neck")) == pytest.approx(math.sin(math.radians(4.0)) ** 2,
                                                                                   rel=1e-4)


@pytest.mark.parametrize("facing_deg", [0.0, 90.0, -135.0])
def test_lean_target_is_forward_along_the_hips_facing_direction(facing_deg):
    """upright_lean_deg: the mean axis is pulled to that forward lean, whichever way the body faces; the same
    lean backwards costs twice the angle."""
    assert float(L.upright_loss(_body(0.0, 3.0, facing_deg), "ankles_neck", 3.0)) < 1e-10
    back = L.upright_loss(_body(0.0, -3.0, facing_deg), "ankles_neck", 3.0)
    assert float(back) == pytest.approx((2 * math.sin(math.radians(3.0))) ** 2, rel=1e-3)


def test_upright_gradient_turns_the_axis_towards_its_target():
    j = _body(0.0, 5.0).requires_grad_()
    L.upright_loss(j, "ankles_neck", 2.0).backward()
    assert torch.isfinite(j.grad).all()
    assert float(j.grad[:, J["neck"], 0].sum()) > 0  # gradient descent moves the neck back
    assert float(j.grad[:, J["left_hip"]].abs().sum()) == 0.0  # the facing direction is not optimised


def test_unknown_upright_axis_or_lean_is_refused():
    with pytest.raises(ValueError, match="upright_axis"):
        EstimatorConfig(upright_axis="head")
    with pytest.raises(ValueError, match="upright_lean_deg"):
        EstimatorConfig(upright_lean_deg=45.0)
    with pytest.raises(ValueError, match="upright axis"):
        L.upright_loss(_body(0.0, 0.0), "head")
