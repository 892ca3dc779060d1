import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def mocap_dir() -> Path | None:
    """Real CMU BVH folder: $GM_MOCAP_DIR or <repo>/../shared/data/mocap; None if absent."""
    d = Path(os.environ.get("GM_MOCAP_DIR", REPO.parent / "shared" / "data" / "mocap"))
    return d if d.is_dir() else None


@pytest.fixture
def mocap() -> Path:
    d = mocap_dir()
    if d is None:
        pytest.skip("real mocap folder not found (set GM_MOCAP_DIR)")
    return d
