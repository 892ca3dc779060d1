"""The moving-camera estimator (thesis 5.4.3, 5.5.2): observations, camera model, initialisation,
losses, the window optimiser, the bias-schedule refinement and the sliding-window driver.
Pure torch/numpy; ``node.py`` is the ROS adapter."""
