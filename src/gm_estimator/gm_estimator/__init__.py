"""gm_estimator."""
