# Experiment 1a (paper Sec. "Coupling Strength", Fig. 6; MODEL.md experiment 1):
# quiescent grid 1 (30 m tank, N = 256 from a 28 m square, U = 0, Gamma = 0), 900 s, M = 16,
# S_phi2 = 0.17, D_phi = 0.01 m^2/s; eps_phi0 in quarter decades from 0.01 to 0.16 rad/s and
# 0.64 (the paper ran 0.01, 0.04, 0.16, 0.64), with the deposit cut at R_s (the paper's,
# tracer.deposit_cutoff = 1) and at 4 R_s, to locate the onset of patches with an interval.
# Paper: mean cluster size grows with eps_phi0, R_min falls, Hex_max and Phi_max rise.
#
#   jelly-sim sweep sweeps/exp1_eps_phi0.yaml --out results/exp1_eps_phi0
#   jelly-sim figures results/exp1_eps_phi0 --out figures
#   jelly-sim sweep sweeps/exp1_eps_phi0.yaml --quick --out results/exp1_eps_phi0_quick
name: exp1_eps_phi0
paper: "Fig. 6"
description: >
  Clustering against the tracer turning strength eps_phi0 on grid 1 (S_phi2 = 0.17,
  D_phi = 0.01 m^2/s).
base: ../config/grid1_quiescent.yaml
set:
  signaling.s_phi2: 0.17
  tracer.d_phi: 0.01
  tracer.gamma: 0.0
grid:
  tracer.deposit_cutoff: [1.0, 4.0]
  signaling.eps_phi0: [0.01, 0.016, 0.025, 0.04, 0.063, 0.1, 0.16, 0.64]
runs: 16
duration: 900
analysis:
  cluster_radius: 0.5          # R_c of grid 1
  csd_window: [30, 200]        # the paper's clustering period
  windows: {onset: [0, 10], end: [800, 900]}
  voronoi: true
  stride: 1                    # every frame (0.5 s), as the paper
snapshots: []                  # Fig. 6a-d: the run's most clustered state (tau*_R) + 900 s
snapshot_at_tau: true
run_files: keep                # ~0.9 MB per simulated minute per run; 256 runs ~ 3.4 GB
figures:
  panels: [summary, snapshots, timeseries, csd_time, csd]
  x: eps_phi0
  series: deposit_cutoff
  xscale: log
  snapshots: {show: [tau_R], select: {deposit_cutoff: 1.0}}
  csd: {select: {eps_phi0: 0.64, deposit_cutoff: 1.0}}
quick:                         # smoke variant (run by the tests): 4 tasks of 40 s
  runs: 2
  duration: 40
  grid:
    tracer.deposit_cutoff: [1.0]
    signaling.eps_phi0: [0.01, 0.64]
  analysis: {csd_window: [20, 40], windows: {onset: [0, 10], end: [30, 40]}}
