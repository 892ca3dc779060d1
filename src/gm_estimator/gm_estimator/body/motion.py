"""``Motion``: one clip of skeleton motion (world z-up, metres), with npz save/load."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


@dataclass
class Motion:
    """A clip on the skeleton model (gm_estimator.body.skeleton).

    fps: frames per second. beta (K,): shape. local_rot (T, 24, 3, 3): joint rotations
    relative to the parent, [0] = pelvis orientation in world. root_trans (T, 3): pelvis in
    world [m]. joints (T, 24, 3): cached FK of the above [m]. Positions are at the
    height-normalised scale (stature ``DEFAULT_HEIGHT_M``); multiply by
    ``height_m / DEFAULT_HEIGHT_M`` for the performer's real scale (``height_m`` = the
    performer's stature estimated from the BVH skeleton). ``meta``: free-form strings
    (source file, skeleton kind, description).
    """

    fps: float
    beta: np.ndarray
    local_rot: np.ndarray
    root_trans: np.ndarray
    joints: np.ndarray
    name: str = ""
    subject: str = ""
    height_m: float = float("nan")
    meta: dict = field(default_factory=dict)

    @property
    def num_frames(self) -> int:
        return int(self.local_rot.shape[0])

    @property
    def duration_s(self) -> float:
        return self.num_frames / self.fps

    def save(self, path: str | Path) -> None:
        """Write a compressed npz (float32 arrays)."""
        meta_keys = np.array(list(self.meta.keys()), dtype=str)
        meta_vals = np.array([str(v) for v in self.meta.values()], dtype=str)
        np.savez_compressed(
            path, fps=np.float64(self.fps), beta=self.beta.astype(np.float32),
            local_rot=self.local_rot.astype(np.float32), root_trans=self.root_trans.astype(np.float32),
            joints=self.joints.astype(np.float32), name=np.str_(self.name), subject=np.str_(self.subject),
            height_m=np.float64(self.height_m), meta_keys=meta_keys, meta_vals=meta_vals)

    @classmethod
    def load(cls, path: str | Path) -> "Motion":
        with np.load(path, allow_pickle=False) as z:
            meta = dict(zip(z["meta_keys"].tolist(), z["meta_vals"].tolist()))
            return cls(float(z["fps"]), z["beta"], z["local_rot"], z["root_trans"], z["joints"],
                       str(z["name"]), str(z["subject"]), float(z["height_m"]), meta)
