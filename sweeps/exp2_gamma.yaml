# Experiment 2 (paper Sec. "Effect of a Tracer Sink", Fig. 9; MODEL.md experiment 2):
# quiescent grid 2 (90 m tank, N = 1024 from a 72 m square), 7200 s, M = 4,
# eps_phi0 = 0.32 rad/s, D_phi = 0.001 m^2/s, S_phi2 = 0.03, R_c = 1 m;
# Gamma scanned from 0.0014 to 0.0032 1/s in steps of 0.0002 around Gamma_crit = J / S_phi2
# (the paper ran 0.0016, 0.0019, 0.0022, 0.0027, 0.003), with the deposit cut at R_s (the
# paper's, tracer.deposit_cutoff = 1) and at 4 R_s (a smoother source), to locate the
# transition with an interval (REPRODUCTION.md).
# Paper: fewer patches as Gamma grows; the largest clusters and largest fluctuations near
# Gamma_crit ~ 0.002 1/s; clusters still seen at 0.0027 1/s; R, Hex and N all mark the
# transition, Hex more gradually.
# Our choices where the paper is silent: cluster sizes averaged over the second hour
# (3600-7200 s); statistics on every fourth frame (2 s; the 20 s smoothing is unaffected)
# without the Voronoi variants; run files deleted once analysed (each is ~0.6 GB; metrics and
# snapshots are kept).
#
#   jelly-sim sweep sweeps/exp2_gamma.yaml --out results/exp2_gamma
name: exp2_gamma
paper: "Fig. 9"
description: >
  Clustering transition against the tracer sink Gamma on grid 2 (eps_phi0 = 0.32 rad/s,
  D_phi = 0.001 m^2/s, S_phi2 = 0.03).
base: ../config/grid2_sink.yaml
set:
  signaling.eps_phi0: 0.32
  signaling.s_phi2: 0.03
  tracer.d_phi: 0.001
grid:
  tracer.deposit_cutoff: [1.0, 4.0]
  tracer.gamma: [0.0014, 0.0016, 0.0018, 0.002, 0.0022, 0.0024, 0.0026, 0.0028, 0.003, 0.0032]
runs: 4
duration: 7200
analysis:
  cluster_radius: 1.0          # R_c of grid 2
  csd_window: [3600, 7200]
  windows: {onset: [0, 10]}
  voronoi: false
  stride: 4
snapshots: [1800, 3600]        # Fig. 9a-d: 7200 s (the final frame)
snapshot_at_tau: true
run_files: drop
figures:
  panels: [summary, snapshots, timeseries, csd_time, csd]
  x: gamma
  series: deposit_cutoff
  gamma_crit: true
  snapshots: {show: [final], select: {deposit_cutoff: 1.0}}
  csd: {select: {gamma: 0.0018, deposit_cutoff: 1.0}}
quick:                         # smoke variant (run by the tests): 2 tasks of 40 s
  runs: 1
  duration: 40
  grid:
    tracer.deposit_cutoff: [1.0]
    tracer.gamma: [0.0016, 0.003]
  snapshots: []
  run_files: keep
  analysis: {csd_window: [20, 40]}
