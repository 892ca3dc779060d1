"""Shared pytest fixtures: repository paths and an isolated ROS domain per test process."""
import os
import pathlib
import sys

import pytest

REPO = pathlib.Path(__file__).resolve().parents[1]
VENV_BIN = pathlib.Path(sys.executable).parent

# Each pytest process gets its own DDS domain so parallel runs and stray nodes never mix.
os.environ.setdefault("ROS_DOMAIN_ID", str(os.getpid() % 150 + 50))
os.environ.setdefault("RCUTILS_COLORIZED_OUTPUT", "0")


def mocap_dir():
    """The shared mocap folder, or None when this machine has no copy."""
    d = pathlib.Path(os.environ.get("GM_MOCAP_DIR", REPO.parent / "shared" / "data" / "mocap"))
    return d if d.is_dir() else None


@pytest.fixture
def repo():
    return REPO


@pytest.fixture
def venv_bin():
    return VENV_BIN
