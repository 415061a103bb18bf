# Experiment 2 (paper Fig. 9): tracer sink on grid 2, quiescent.
# 90 m tank, 41 x 41 cells, N = 1024 agents starting in a 72 m square, 7200 s, M = 4 runs.
# Scanned: tracer.gamma in {0.0016, 0.0019, 0.0022, 0.0027, 0.003} 1/s; Gamma_crit = J / S_phi2.
agents:
  n: 1024
  init_box: 72.0
tank:
  size: 90.0
  cells: 41
run:
  dt: 0.01
  duration: 7200.0
  seed: 1
signaling:
  eps_phi0: 0.32
  s_phi2: 0.03
tracer:
  c_phi: 0.00031
  r_s: 2.0
  deposit_cutoff: 1.0          # a closure deposits on the fluid cells within R_s (Appendix B)
  d_phi: 0.001
  gamma: 0.0022
flow:
  kind: none
output:
  interval: 0.5
