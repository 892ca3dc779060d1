"""gm_detect."""
