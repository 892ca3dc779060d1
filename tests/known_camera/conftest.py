"""Fixtures of the known-camera regressor tests: procedural motion (no corpus needed)."""
import pytest
import torch

from gm_estimator.body import procedural
from gm_estimator.body.skeleton import SkeletonModel
from gm_estimator.static_camera.data import clip_from_motion

torch.set_num_threads(1)


@pytest.fixture(scope="session")
def skeleton():
    return SkeletonModel()


@pytest.fixture(scope="session")
def walk_clips():
    """Procedural walks (straight, turning, with a stop): motion no model was trained on."""
    specs = [dict(duration=6.0, speed=1.2, turn_rate=0.0, stop=1.0), dict(duration=6.0, speed=1.0, turn_rate=0.4),
             dict(duration=5.0, speed=1.4, turn_rate=-0.3, stop=0.5)]
    return [clip_from_motion(procedural.walk(seed=i, **s).to_motion(name=f"proc_{i}")) for i, s in enumerate(specs)]
