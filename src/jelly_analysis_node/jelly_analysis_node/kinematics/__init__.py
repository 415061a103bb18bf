"""Kinematics of tracked animals: the model's individual parameters estimated from
``tracking.Tracks`` (ROS-free; no simulator needed).

- ``segments``: per-animal segments between long gaps and suspected id switches, and the
  ``DataUsed`` summary of how much of a recording an estimate used;
- ``heading``: ``HeadingDynamics``, mean speed, V0 and the heading noise (lambda_theta,
  D_theta, tau_p) by maximum likelihood of a state-space model, bias-corrected by a
  parametric bootstrap, with intervals from a bootstrap over animals;
- ``state_space``: that model, its Kalman-filter log-likelihood and its simulation;
- ``pulse``: ``BellPulse``, Omega and J_v from the speed spectrum, or not identified;
- ``contacts``: ``InteractionRadius``, R_i from the pair correlation g(r);
- ``walls``: ``WallTurning``, the onset distance and the turning rate of wall turning.
"""
