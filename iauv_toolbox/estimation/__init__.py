"""Estimation: the paper's EKF-SLAM (§4)."""
