"""Source-position estimators: ``base`` (the plug-in interface), ``ekf`` (the paper's
EKF on filterpy) and ``grid`` (an exact point-mass Bayes filter, the default)."""
