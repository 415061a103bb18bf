# Experiment 3b (paper Fig. 12; MODEL.md experiment 3): the inflow tank with all three
# behaviours (config/grid2_flow.yaml), eps_phi0 in {0, 0.01, 0.02, 0.04, 0.08, 0.16} rad/s,
# 7200 s: the swarm at 7200 s (Fig. 12a-f) and the time-averaged densities rho-bar
# (Fig. 12g-l). Paper: the area density of clusters depends on eps_phi0; stronger coupling to
# phi makes the inlet cluster less prominent ("distraction"); rho-bar marks the regions that
# host clusters. M = 1 (the paper shows single runs; raise with --runs).
#
#   jelly-sim sweep sweeps/exp3_eps_phi0.yaml --out results/exp3_eps_phi0
name: exp3_eps_phi0
paper: "Fig. 12"
description: >
  Swarms and time-averaged densities in the inflow tank against eps_phi0 (all behaviours on).
base: ../config/grid2_flow.yaml
grid:
  signaling.eps_phi0: [0.0, 0.01, 0.02, 0.04, 0.08, 0.16]
runs: 1
duration: 7200
analysis:
  cluster_radius: 1.0
  csd_window: [3600, 7200]
  voronoi: false
  stride: 4
snapshots: []
snapshot_at_tau: false
run_files: drop
figures:
  panels: [snapshots, density, timeseries]
  snapshots: {show: [final]}
quick:                         # smoke variant (run by the tests): 2 tasks of 40 s
  duration: 40
  grid:
    signaling.eps_phi0: [0.0, 0.16]
  run_files: keep
  analysis: {csd_window: [20, 40]}
