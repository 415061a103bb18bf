"""jelly-sim fit: the twin of a tank from its tracked animals (tank, kinematics, collective
parameters by simulation-based inference, fit quality, FIT.yaml and its report)."""
