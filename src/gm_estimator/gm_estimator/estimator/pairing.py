"""Pairs each frame's 2D keypoints with its local 3D pose (two topics, possibly out of step) and
keeps the frame stream strictly increasing. Pure; the node feeds it from its subscriptions."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional

MAX_WAIT_FRAMES = 3
"""A frame whose local pose has not arrived when keypoints of this many later frames have is
released without it (its local-pose confidence is zero)."""


@dataclass
class PairedFrame:
    frame_index: int
    keypoints: Any
    pose: Optional[Any]


@dataclass
class FramePairer:
    max_wait_frames: int = MAX_WAIT_FRAMES
    last_released: int = -1
    counts: dict = field(default_factory=lambda: {"late": 0, "duplicate": 0, "without_pose": 0})
    _kp: dict = field(default_factory=dict)
    _pose: dict = field(default_factory=dict)

    def add_keypoints(self, frame_index: int, msg) -> list[PairedFrame]:
        i = int(frame_index)
        if i <= self.last_released:
            self.counts["late" if i not in self._kp else "duplicate"] += 1
            return []
        if i in self._kp:
            self.counts["duplicate"] += 1
            return []
        self._kp[i] = msg
        return self._release()

    def add_pose(self, frame_index: int, msg) -> list[PairedFrame]:
        i = int(frame_index)
        if i <= self.last_released or i in self._pose:
            return []
        self._pose[i] = msg
        return self._release()

    def flush(self) -> list[PairedFrame]:
        """Release everything pending (end of stream)."""
        return self._release(force=True)

    def _release(self, force: bool = False) -> list[PairedFrame]:
        out = []
        while self._kp:
            i = min(self._kp)
            newest = max(self._kp)
            has_pose = i in self._pose
            no_person = not getattr(self._kp[i], "person_detected", True)
            if not (has_pose or no_person or force or newest - i >= self.max_wait_frames):
                break
            kp = self._kp.pop(i)
            pose = self._pose.pop(i, None)
            if pose is None and not no_person:
                self.counts["without_pose"] += 1
            out.append(PairedFrame(i, kp, pose))
            self.last_released = i
        for j in [j for j in self._pose if j <= self.last_released]:
            del self._pose[j]
        return out
