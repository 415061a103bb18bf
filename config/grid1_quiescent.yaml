# Experiment 1 (paper Figs. 6-8): quiescent grid 1, no sink.
# 30 m tank, 41 x 41 cells, N = 256 agents starting in a 28 m square, 900 s.
# Scanned: signaling.eps_phi0 in {0.01, 0.04, 0.16, 0.64} (S_phi2 = 0.17, D_phi = 0.01);
# then eps_phi0 = 0.32 with signaling.s_phi2 in 0.01..0.5 and tracer.d_phi in {0.001, ...}.
agents:
  n: 256
  init_box: 28.0
tank:
  size: 30.0
  cells: 41
run:
  dt: 0.01
  duration: 900.0
  seed: 1
signaling:
  eps_phi0: 0.16
  s_phi1: 400.0
  s_phi2: 0.17
tracer:
  c_phi: 0.0083
  r_s: 1.0
  deposit_cutoff: 1.0          # a closure deposits on the fluid cells within R_s (Appendix B)
  d_phi: 0.01
  gamma: 0.0
flow:
  kind: none
output:
  interval: 0.5
