"""State estimation on the simple model: the scaled unscented transform and the GP-UKF built on it."""
