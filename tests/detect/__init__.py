"""Tests of gm_detect (issue 5)."""
