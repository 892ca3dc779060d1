"""Fixtures for the detector tests: a real photo of a person shipped with an installed package."""
import pathlib

import numpy as np
import pytest


def photo_path() -> pathlib.Path | None:
    """Grace Hopper's portrait (head and shoulders, frontal), shipped in matplotlib's sample data."""
    try:
        import matplotlib
    except ImportError:
        return None
    p = pathlib.Path(matplotlib.get_data_path()) / "sample_data" / "grace_hopper.jpg"
    return p if p.exists() else None


@pytest.fixture(scope="session")
def person_bgr() -> np.ndarray:
    """(600, 512, 3) uint8 BGR photo of a person."""
    import cv2

    p = photo_path()
    if p is None:
        pytest.skip("no sample photo of a person installed (matplotlib sample_data)")
    img = cv2.imread(str(p), cv2.IMREAD_COLOR)
    assert img is not None
    return img


@pytest.fixture(scope="session")
def blank_bgr() -> np.ndarray:
    """A uniform grey image: no person."""
    return np.full((480, 360, 3), 127, np.uint8)
