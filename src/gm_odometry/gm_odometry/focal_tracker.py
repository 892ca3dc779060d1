"""Running focal self-calibration next to the odometry stream (shared by the node and gm-estimate).

Consecutive frames at 30 fps have too little baseline for F to fix the focal (bench_focal.py: the gap
cost is flat), so every ``stride``-th frame i is also matched with frame i - ``span`` (cached features,
``VisualOdometry.match_pair``), and every ``update_every`` frames the focal is re-estimated from those
pairs (``VisualOdometry.focal_estimate``). Where the fundamental pairs do not fix it (a camera that turns
but hardly moves has homography pairs only), the span pairs' homographies are tried
(``VisualOdometry.focal_estimate_rotating``, rotating-camera calibration). A well-posed estimate is adopted
by the odometry for E and R-from-H, and handed to the estimator as a prior.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from .odometry import VisualOdometry
from .self_calibration import FocalEstimate

DEFAULT_SPAN = 8
DEFAULT_STRIDE = 2
DEFAULT_UPDATE_EVERY = 15
STREAM_CACHE_FUNDAMENTALS = 300
"""F matrices a stream keeps for the estimate (consecutive and span pairs, newest first): bounds the
memory and the time of an update (~60 ms for ~70 pairs) on streams of any length."""


def usable_as_prior(est: Optional[FocalEstimate]) -> bool:
    """An estimate worth handing to the estimator as a prior: not at a bound of the search range, and
    what the estimator itself accepts (gm_estimator.estimator.sliding.focal_usable_as_prior)."""
    from gm_estimator.estimator.sliding import focal_usable_as_prior

    return est is not None and not est.at_bound and focal_usable_as_prior(est.focal_px, est.rel_std, est.pairs_used)


@dataclass
class FocalTracker:
    vo: VisualOdometry
    span: int = DEFAULT_SPAN
    stride: int = DEFAULT_STRIDE
    update_every: int = DEFAULT_UPDATE_EVERY
    latest: Optional[FocalEstimate] = None
    _since: int = 0

    def __post_init__(self):
        if self.span < 2 or self.stride < 1 or self.update_every < 1:
            raise ValueError(f"focal tracker: span >= 2, stride >= 1, update_every >= 1 "
                             f"(got {self.span}, {self.stride}, {self.update_every})")
        if self.span >= self.vo.params.cache_frames:
            raise ValueError(f"focal span {self.span} needs more cached frames than {self.vo.params.cache_frames}")

    def uses_frame(self, frame_index: int) -> bool:
        """Whether after_frame ever pairs this frame (as the later frame i or the earlier i - span); a pass that
        only self-calibrates needs no features of the others (VisualOdometry.add_features)."""
        i = int(frame_index)
        return i % self.stride == 0 or (i + self.span) % self.stride == 0

    def after_frame(self, frame_index: int) -> Optional[FocalEstimate]:
        """Call after ``vo.process(frame_index, ...)``. Returns a new estimate when one was computed."""
        i = int(frame_index)
        if i >= self.span and i % self.stride == 0:
            self.vo.match_pair(i - self.span, i)
        self._since += 1
        if self._since < self.update_every:
            return None
        self._since = 0
        return self.estimate_now()

    def estimate_now(self) -> FocalEstimate:
        """Re-estimate the focal from the pairs matched so far (e.g. at the end of a recorded bag, whose last
        frames no periodic update saw); a well-posed estimate is adopted by the odometry."""
        est = self.vo.focal_estimate(min_span=self.span, max_span=self.span)
        if not est.well_posed:
            rotating = self.vo.focal_estimate_rotating(min_span=self.span, max_span=self.span)
            if rotating.well_posed:
                est = rotating
        self.latest = est
        if est.well_posed:
            self.vo.set_focal(est.focal_px)
        return est

    @property
    def well_posed(self) -> bool:
        return self.latest is not None and self.latest.well_posed
