"""Simulated detector: a seeded noise model turning true BlazePose landmarks into detections.

This is the ground-truth-to-detections adapter for synthetic bags. Its outputs carry
``detector = "SIMULATED:<params summary>"`` (:meth:`NoiseParams.summary`) so that they can
never pass for real detections; see :mod:`gm_detect.simulated_detector_node`.

Noise model, per frame (all draws from ``numpy.random.default_rng(SeedSequence([seed,
frame_index]))``, so a frame's detections depend only on (seed, frame_index, truth), not on
message timing or on which frames were processed before):

1. **Missed frame.** With probability ``missed_frame_prob`` the person is not detected
   (``person_detected = False``, empty arrays). Also when fewer than ``min_joints_in_image``
   landmarks are in front of the camera and inside the image.
2. **Confidence.** Per landmark ``c ~ Beta(conf_beta_a, conf_beta_b)`` (default mean 0.86).
   Landmarks outside the image get ``c *= off_image_conf_scale``; behind the camera ``c = 0``.
3. **Pixel noise.** Gaussian, per axis, ``sigma_j = pixel_sigma_px * (1 + low_conf_gain *
   (1 - c_j))``: confident landmarks are accurate, uncertain ones worse (as for real CNN
   detectors, whose error grows as their confidence falls).
4. **Gross outliers.** With probability ``outlier_rate * (1 - c_j)`` a landmark additionally
   moves by a Gaussian of std ``outlier_sigma_frac * bbox_height`` (bbox of the in-front true
   landmarks, at least ``MIN_BBOX_PX``): a limb swap or a wrong part, sized with the person.
5. **Missed joints.** With probability ``missed_joint_prob`` a landmark gets ``c = 0``
   ("missing" in gm_msgs/Keypoints2D); its (u, v) keep the noisy value and must be ignored.
6. **Local 3D.** The true local pose is re-centred on the mid-hip point, then each landmark
   gets Gaussian noise of std ``xyz_sigma_m = (sx, sy, sz)`` metres along the camera axes
   (depth z worst, as for monocular lifting), scaled by the same ``(1 + low_conf_gain *
   (1 - c))``. The right-hip error is set to minus the left-hip error so the noisy pose stays
   exactly hip-centred while every landmark's error keeps std sigma.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import NamedTuple

import numpy as np

from gm_estimator.body.topology import BLAZEPOSE_INDEX, NUM_BLAZEPOSE

from .messages import SIMULATED_PREFIX

__all__ = ["NoiseParams", "SimulatedDetector", "SimulatedDetection", "MIN_BBOX_PX",
           "LEFT_HIP", "RIGHT_HIP", "project_to_camera"]

LEFT_HIP = BLAZEPOSE_INDEX["left_hip"]
RIGHT_HIP = BLAZEPOSE_INDEX["right_hip"]
MIN_BBOX_PX = 20.0
"""Lower bound of the bbox height used to size gross outliers (tiny/degenerate persons)."""
MIN_DEPTH_M = 0.05
"""Landmarks closer than this in front of the camera count as behind it (no projection)."""


@dataclass(frozen=True)
class NoiseParams:
    """Parameters of the noise model (module docstring). Units in the names."""
    pixel_sigma_px: float = 3.0
    conf_beta_a: float = 6.0
    conf_beta_b: float = 1.0
    low_conf_gain: float = 3.0
    outlier_rate: float = 0.1
    outlier_sigma_frac: float = 0.15
    missed_frame_prob: float = 0.02
    missed_joint_prob: float = 0.03
    off_image_conf_scale: float = 0.2
    min_joints_in_image: int = 8
    xyz_sigma_x_m: float = 0.02
    xyz_sigma_y_m: float = 0.02
    xyz_sigma_z_m: float = 0.05

    def __post_init__(self):
        for name in ("pixel_sigma_px", "low_conf_gain", "outlier_sigma_frac", "xyz_sigma_x_m",
                     "xyz_sigma_y_m", "xyz_sigma_z_m"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        for name in ("outlier_rate", "missed_frame_prob", "missed_joint_prob",
                     "off_image_conf_scale"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if self.conf_beta_a <= 0 or self.conf_beta_b <= 0:
            raise ValueError("conf_beta_a and conf_beta_b must be > 0")
        if not 0 <= self.min_joints_in_image <= NUM_BLAZEPOSE:
            raise ValueError(f"min_joints_in_image must be in [0, {NUM_BLAZEPOSE}]")

    @property
    def xyz_sigma_m(self) -> np.ndarray:
        return np.array([self.xyz_sigma_x_m, self.xyz_sigma_y_m, self.xyz_sigma_z_m])

    def summary(self) -> str:
        """Compact one-line description, used after "SIMULATED:" in the ``detector`` field."""
        return (f"px={self.pixel_sigma_px:g},conf=beta({self.conf_beta_a:g},{self.conf_beta_b:g}),"
                f"gain={self.low_conf_gain:g},outl={self.outlier_rate:g}*(1-c)@"
                f"{self.outlier_sigma_frac:g}h,miss_f={self.missed_frame_prob:g},"
                f"miss_j={self.missed_joint_prob:g},offimg={self.off_image_conf_scale:g},"
                f"xyz_mm={1e3 * self.xyz_sigma_x_m:g}/{1e3 * self.xyz_sigma_y_m:g}/"
                f"{1e3 * self.xyz_sigma_z_m:g}")

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    def as_dict(self) -> dict:
        return asdict(self)


class SimulatedDetection(NamedTuple):
    """u, v: (N,) pixels; conf: (N,) [0, 1]; xyz: (N, 3) metres, mid-hip origin, camera axes.
    N = 33, or 0 when ``person_detected`` is False."""
    u: np.ndarray
    v: np.ndarray
    conf: np.ndarray
    xyz: np.ndarray
    person_detected: bool


_EMPTY = SimulatedDetection(np.zeros(0, np.float32), np.zeros(0, np.float32),
                            np.zeros(0, np.float32), np.zeros((0, 3), np.float32), False)


class SimulatedDetector:
    """Pure core of the simulated detector (no ROS). ``seed``: non-negative int."""

    def __init__(self, params: NoiseParams | None = None, seed: int = 0):
        if int(seed) < 0:
            raise ValueError(f"seed must be >= 0, got {seed}")
        self.params = params or NoiseParams()
        self.seed = int(seed)

    @property
    def name(self) -> str:
        """The ``detector`` field: ``SIMULATED:<params>,seed=<seed>``."""
        return f"{SIMULATED_PREFIX}{self.params.summary()},seed={self.seed}"

    def rng(self, frame_index: int) -> np.random.Generator:
        return np.random.default_rng(np.random.SeedSequence([self.seed, int(frame_index)]))

    def detect(self, keypoints_px: np.ndarray, local3d: np.ndarray, frame_index: int,
               image_size: tuple[int, int] | None = None,
               in_front: np.ndarray | None = None) -> SimulatedDetection:
        """Noisy detections of one frame.

        keypoints_px: (33, 2) true pixel positions (u, v).
        local3d: (33, 3) true landmarks in camera axes, metres (any origin; re-centred on mid-hip).
        frame_index: frame number; with the seed it fixes every random draw.
        image_size: (width, height) px; None = no image bounds (nothing is "off-image").
        in_front: (33,) bool, landmark in front of the camera; None = all in front.
        Returns a :class:`SimulatedDetection` (u, v, conf, xyz, person_detected).
        """
        p = self.params
        kp = np.asarray(keypoints_px, dtype=np.float64)
        x3 = np.asarray(local3d, dtype=np.float64)
        n = NUM_BLAZEPOSE
        if kp.shape != (n, 2) or x3.shape != (n, 3):
            raise ValueError(f"expected keypoints_px (33, 2) and local3d (33, 3), got {kp.shape}, "
                             f"{x3.shape}")
        front = np.ones(n, bool) if in_front is None else np.asarray(in_front, bool).reshape(n)
        front &= np.all(np.isfinite(kp), axis=1)
        rng = self.rng(frame_index)
        # Every draw happens, in a fixed order, whatever the outcome: a frame's noise is then a
        # function of (seed, frame_index) alone.
        u_miss_frame = rng.random()
        conf = rng.beta(p.conf_beta_a, p.conf_beta_b, size=n)
        g_px = rng.standard_normal((n, 2))
        u_outlier = rng.random(n)
        g_outlier = rng.standard_normal((n, 2))
        u_miss_joint = rng.random(n)
        g_xyz = rng.standard_normal((n, 3))

        if image_size is not None:
            w, h = image_size
            inside = (kp[:, 0] >= 0) & (kp[:, 0] < w) & (kp[:, 1] >= 0) & (kp[:, 1] < h) & front
        else:
            inside = front.copy()
        if u_miss_frame < p.missed_frame_prob or int(inside.sum()) < max(p.min_joints_in_image, 1):
            return _EMPTY

        conf = np.where(inside, conf, conf * p.off_image_conf_scale)
        conf[~front] = 0.0
        scale = 1.0 + p.low_conf_gain * (1.0 - conf)
        uv = kp + g_px * (p.pixel_sigma_px * scale)[:, None]
        bb = kp[front]
        bbox_h = max(float(bb[:, 1].max() - bb[:, 1].min()), MIN_BBOX_PX)
        is_out = u_outlier < p.outlier_rate * (1.0 - conf)
        uv[is_out] += g_outlier[is_out] * (p.outlier_sigma_frac * bbox_h)
        conf[u_miss_joint < p.missed_joint_prob] = 0.0
        uv[~front] = 0.0  # no projection exists; confidence is 0 there

        err = g_xyz * p.xyz_sigma_m[None, :] * scale[:, None]
        err[RIGHT_HIP] = -err[LEFT_HIP]  # keeps the mid-hip exactly at the origin
        centred = x3 - 0.5 * (x3[LEFT_HIP] + x3[RIGHT_HIP])
        xyz = centred + err
        return SimulatedDetection(uv[:, 0].astype(np.float32), uv[:, 1].astype(np.float32),
                                  conf.astype(np.float32), xyz.astype(np.float32), True)


def project_to_camera(points_world: np.ndarray, R_wc: np.ndarray, c: np.ndarray,
                      K: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World points -> (uv (N, 2) px, p_cam (N, 3) m, in_front (N,) bool).

    R_wc, c: T_world_camera (camera-to-world rotation and camera centre, docs/CONVENTIONS.md);
    K: (3, 3) intrinsics. ``p_cam = R_wc.T @ (p - c)``; points with z < MIN_DEPTH_M get uv = nan.
    """
    p_cam = (np.asarray(points_world, np.float64) - np.asarray(c, np.float64)) @ np.asarray(R_wc)
    z = p_cam[:, 2]
    in_front = z > MIN_DEPTH_M
    with np.errstate(divide="ignore", invalid="ignore"):
        hom = p_cam @ np.asarray(K, np.float64).T
        uv = hom[:, :2] / hom[:, 2:3]
    uv[~in_front] = np.nan
    return uv, p_cam, in_front
