"""gm_odometry."""
