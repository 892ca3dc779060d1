"""Fixtures of the known-camera regressor tests: the static-camera tests' procedural motion (no corpus
needed); one definition serves both packages."""
from ..static_camera.conftest import skeleton, walk_clips  # noqa: F401 (pytest fixtures)
