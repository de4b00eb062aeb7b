"""Pose estimation: an EKF fusing wheel odometry, the gyro and laser scan-matching corrections."""
