# Experiment 2 (paper Sec. "Effect of a Tracer Sink", Fig. 8; MODEL.md experiment 2):
# quiescent grid 2 (90 m tank, N = 1024 from a 72 m square), 7200 s, M = 4,
# eps_phi0 = 0.32 rad/s, D_phi = 0.001 m^2/s, S_phi2 = 0.03, R_c = 1 m;
# Gamma in {0.0016, 0.0019, 0.0022, 0.0027, 0.003} 1/s around Gamma_crit = J / S_phi2.
# Paper: fewer patches as Gamma grows; the largest clusters and largest fluctuations near
# Gamma_crit ~ 0.002 1/s; clusters still seen at 0.0027 1/s; R, Hex and N all mark the
# transition, Hex more gradually.
# Our choices where the paper is silent: cluster sizes averaged over the second hour
# (3600-7200 s); statistics on every second frame (1 s; the 20 s smoothing is unaffected);
# run files deleted once analysed (each is ~0.6 GB; metrics and snapshots are kept).
#
#   jelly-sim sweep sweeps/exp2_gamma.yaml --out results/exp2_gamma
name: exp2_gamma
paper: "Fig. 8"
description: >
  Clustering transition against the tracer sink Gamma on grid 2 (eps_phi0 = 0.32 rad/s,
  D_phi = 0.001 m^2/s, S_phi2 = 0.03).
base: ../config/grid2_sink.yaml
set:
  signaling.eps_phi0: 0.32
  signaling.s_phi2: 0.03
  tracer.d_phi: 0.001
grid:
  tracer.gamma: [0.0016, 0.0019, 0.0022, 0.0027, 0.003]
runs: 4
duration: 7200
analysis:
  cluster_radius: 1.0          # R_c of grid 2
  csd_window: [3600, 7200]
  windows: {onset: [0, 10]}
  voronoi: true
  stride: 2
snapshots: [1800, 3600]        # Fig. 8a-d: 7200 s (the final frame)
snapshot_at_tau: true
run_files: drop
figures:
  panels: [summary, snapshots, timeseries, csd_time, csd]
  x: gamma
  gamma_crit: true
  snapshots: {show: [final]}
  csd: {select: {gamma: 0.0019}}
quick:                         # smoke variant (run by the tests): 2 tasks of 40 s
  runs: 1
  duration: 40
  grid:
    tracer.gamma: [0.0016, 0.003]
  snapshots: []
  run_files: keep
  analysis: {csd_window: [20, 40]}
