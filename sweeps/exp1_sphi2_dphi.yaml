# Experiment 1b (paper Sec. "Tracer and Clustering", Figs. 4, 7, 8; MODEL.md experiment 1):
# quiescent grid 1 (N = 256, U = 0, Gamma = 0), 900 s, M = 16, eps_phi0 = 0.32 rad/s;
# S_phi2 in 0.01..0.5 and D_phi in {0.001, ...} m^2/s. The paper names S_phi2 = 0.01, 0.41
# and the ends 0.01..0.5, D_phi = 0.001 (Fig. 7a) and 0.01 (Fig. 6) but not the full grids:
# ours are 7 S_phi2 values and D_phi a decade either side of 0.01 (our choice).
# Paper: R_min falls with D_phi and grows ~ S_phi2 at low sensitivity (S_phi2 -> 0.5);
# tau*_R > tau*_Phi; N-bar is largest for small S_phi2 and large D_phi and returns to its
# random value as S_phi2 -> 0.5; phi_tank rises at J = 0.003 1/s before clustering.
#
#   jelly-sim sweep sweeps/exp1_sphi2_dphi.yaml --out results/exp1_sphi2_dphi
name: exp1_sphi2_dphi
paper: "Figs. 4, 7, 8"
description: >
  Clustering against the tracer sensitivity S_phi2 and diffusivity D_phi on grid 1
  (eps_phi0 = 0.32 rad/s).
base: ../config/grid1_quiescent.yaml
set:
  signaling.eps_phi0: 0.32
  tracer.gamma: 0.0
grid:
  tracer.d_phi: [0.001, 0.01, 0.1]
  signaling.s_phi2: [0.01, 0.03, 0.1, 0.17, 0.3, 0.41, 0.5]
runs: 16
duration: 900
analysis:
  cluster_radius: 0.5
  csd_window: [30, 200]
  windows: {onset: [0, 10], end: [800, 900]}
  voronoi: true
  stride: 1
snapshots: [100]               # Fig. 4a is taken at 100 s
snapshot_at_tau: true          # Fig. 8: at the clustering time tau*_R
run_files: keep                # 336 runs ~ 4.5 GB
figures:
  panels: [summary, times, transients, clusters, csd_time, csd, snapshots, timeseries]
  x: s_phi2
  series: d_phi
  transients: {select: {d_phi: 0.001}}
  csd: {select: {s_phi2: 0.01, d_phi: 0.001}}        # Fig. 4c
  csd_time: {select: {s_phi2: 0.01, d_phi: 0.001}}   # Fig. 4b
  clusters: {select: {s_phi2: 0.01, d_phi: 0.001}, time: 100}   # Fig. 4a
  snapshots: {show: [tau_R], rows: d_phi}
quick:                         # smoke variant (run by the tests): 4 tasks of 40 s
  runs: 1
  duration: 40
  grid:
    tracer.d_phi: [0.001, 0.01]
    signaling.s_phi2: [0.01, 0.41]
  snapshots: [30]
  analysis: {csd_window: [20, 40], windows: {onset: [0, 10], end: [30, 40]}}
