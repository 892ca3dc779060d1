"""Iterative refinement with growing biases (thesis 5.5.2, table 5.2): the bias schedule and the
test of whether the cVAE and odometry camera paths agree. Pure."""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from .camera import relative_motion
from .config import SCHEDULES


@dataclass(frozen=True)
class BiasSchedule:
    """b_i for refinement iteration i = 1, 2, ...: ``zero`` (0), ``constant`` (k) or ``linear`` (i * k).

    The same b_i is sent to odometry as b_cVAE (eq. 5.23); the estimator's own b_RANSAC is b_i times
    its loss scale (``EstimatorConfig.bias_scale``), because its loss is in different units."""

    kind: str = "linear"
    k: float = 20.0

    def __post_init__(self):
        if self.kind not in SCHEDULES:
            raise ValueError(f"bias schedule {self.kind!r}: one of {', '.join(SCHEDULES)}")
        if self.k < 0:
            raise ValueError(f"bias k must be >= 0, got {self.k}")

    def weight(self, iteration: int) -> float:
        if iteration < 1:
            raise ValueError(f"refinement iterations count from 1, got {iteration}")
        if self.kind == "zero":
            return 0.0
        if self.kind == "constant":
            return float(self.k)
        return float(iteration * self.k)


@dataclass
class PathAgreement:
    """Mean differences over the frame pairs both paths describe: rotation (deg) and translation
    direction (deg, pairs where odometry knows it). NaN when there is nothing to compare."""

    rotation_deg: float
    translation_deg: float
    pairs: int

    def within(self, rotation_tol_deg: float, translation_tol_deg: float) -> bool:
        if self.pairs == 0:
            return False
        t_ok = math.isnan(self.translation_deg) or self.translation_deg <= translation_tol_deg
        return self.rotation_deg <= rotation_tol_deg and t_ok


def path_agreement(R_wc: torch.Tensor, centre: torch.Tensor, odometry) -> PathAgreement:
    """Compare a camera path (T poses) with a ``WindowOdometry`` of the same frames."""
    R_ba, t_ba = relative_motion(R_wc.double(), centre.double())
    rv, tk = odometry.rot_valid, odometry.trans_known
    if int(rv.sum()) == 0:
        return PathAgreement(float("nan"), float("nan"), 0)
    M = R_ba[rv].transpose(-1, -2) @ odometry.rotation[rv].double()
    cos = ((M.diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2).clamp(-1, 1)
    rot = torch.rad2deg(torch.arccos(cos)).mean().item()
    trans = float("nan")
    if int(tk.sum()):
        tn = t_ba[tk] / t_ba[tk].norm(dim=-1, keepdim=True).clamp(min=1e-9)
        c = (tn * odometry.translation[tk].double()).sum(-1).clamp(-1, 1)
        trans = torch.rad2deg(torch.arccos(c)).mean().item()
    return PathAgreement(rot, trans, int(rv.sum()))
