"""The ground the subject has already walked on, remembered across windows: a few ground levels (world z,
m) made of the planted feet of the frames already emitted as final.

Why: each window fits its images as well with its feet a centimetre higher, and the next window starts
from there, so a level walk climbs in the estimate (real walks: the lower foot's height error rose 2.4-7.8
cm over 3-4 s on 10 of 12 flat mocap bags while the camera height stayed within 0.8 cm, twentieth
session; the per-window diagnostic of the twenty-first session saw each window's new frames about 1 cm above
its kept ones). The
overlap term only ties a window to the 15 frames it shares with the previous one; the memory ties its
planted feet to every level seen before, robustly (``losses.ground_memory_loss``), so that a real step
onto a box is left alone and becomes a level of its own once the subject has stood on it.

Frames: world z up, metres (the estimate's world, docs/CONVENTIONS.md). A memory belongs to one chain of
warm windows: a cold window starts a new world, and the memory with it (``clear``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

PLANTED_CONTACT = 0.5
"""A foot sample is remembered where its contact weight (``losses.contact_weights``) exceeds this."""
MIN_LEVEL_SAMPLES = 8
"""Planted-foot samples (frames x feet) a new level needs: fewer are a foot caught mid-step."""
MERGE_FACTOR = 2.0
"""A sample within MERGE_FACTOR x robust_m of a level belongs to it (the Welsch pull peaks at robust_m
and has faded by 3 x robust_m); real steps (0.1-0.3 m) are well outside."""


@dataclass
class GroundLevel:
    """One remembered level: height_m world z of the planted feet on it; weight the samples behind it,
    fading with the memory's time constant."""

    height_m: float
    weight: float


class GroundMemory:
    """Remembered ground levels of the emitted frames.

    robust_m: the robust scale of the memory term, m (levels closer than MERGE_FACTOR x robust_m are one);
    memory_frames: time constant of the forgetting, frames (a level's old samples fade as exp(-frames /
    memory_frames), so a long walk over a gentle real slope follows it)."""

    def __init__(self, robust_m: float, memory_frames: float):
        self._levels: list[GroundLevel] = []
        self.configure(robust_m, memory_frames)

    def configure(self, robust_m: float, memory_frames: float) -> None:
        """Set the scales (a changed estimator configuration); the levels are kept."""
        if not robust_m > 0:
            raise ValueError(f"robust_m must be > 0, got {robust_m}")
        if not memory_frames > 0:
            raise ValueError(f"memory_frames must be > 0, got {memory_frames}")
        self.merge_m = MERGE_FACTOR * float(robust_m)
        self.memory_frames = float(memory_frames)

    def clear(self) -> None:
        self._levels = []

    def heights(self) -> np.ndarray:
        """(L,) the remembered levels' heights, m world z (empty before the first window is emitted)."""
        return np.array([lv.height_m for lv in self._levels], dtype=np.float64)

    def remember(self, foot_z: np.ndarray, contact: np.ndarray) -> None:
        """Add the emitted frames' planted feet. foot_z (N, 2) m world z of the two foot joints
        (``FOOT_JOINTS``); contact (N, 2) their contact weights in [0, 1]. NaN samples are skipped."""
        foot_z = np.asarray(foot_z, dtype=np.float64)
        contact = np.asarray(contact, dtype=np.float64)
        if foot_z.shape != contact.shape:
            raise ValueError(f"foot_z {foot_z.shape} and contact {contact.shape} differ")
        fade = math.exp(-foot_z.shape[0] / self.memory_frames)
        for lv in self._levels:
            lv.weight *= fade
        z = foot_z[(contact > PLANTED_CONTACT) & np.isfinite(foot_z)]
        if z.size == 0:
            return
        free = np.ones(z.size, dtype=bool)
        if self._levels:
            h = self.heights()
            nearest = np.argmin(np.abs(z[:, None] - h[None]), axis=1)
            close = np.abs(z - h[nearest]) <= self.merge_m
            for i, lv in enumerate(self._levels):
                mine = z[close & (nearest == i)]
                if mine.size:  # running mean: the old samples (weight) against the new ones
                    lv.height_m = (lv.weight * lv.height_m + mine.sum()) / (lv.weight + mine.size)
                    lv.weight += mine.size
            free = ~close
        rest = z[free]
        if rest.size >= MIN_LEVEL_SAMPLES:  # a new level where enough of the rest agree
            centre = float(np.median(rest))
            on = rest[np.abs(rest - centre) <= self.merge_m]
            if on.size >= MIN_LEVEL_SAMPLES:
                self._levels.append(GroundLevel(float(on.mean()), float(on.size)))
