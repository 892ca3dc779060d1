"""Training data: motion corpus built from real BVH mocap (gm-data)."""
