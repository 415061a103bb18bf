# Experiment 3a (paper Sec. "Interplay of environmental stimulus, ignorance and coherence",
# Figs. 10, 11; MODEL.md experiment 3): the inflow tank on grid 2 (config/grid2_flow.yaml:
# inlet jet 0.1 m/s, outlet lower right, Gamma = 0, D_phi = 0.05 m^2/s, S_phi2 = 0.03,
# S_U2 = 0.03 m/s, S_C2 = 0.005 1/s), N = 1024, 7200 s, the four behaviours of Fig. 11,
# snapshots at 300, 600, 900, 1200, 3600, 4800 s (and 7200 s).
# Paper: (a-f) passive agents end up in front of the outlet; (g-l) tracer only: clusters form,
# merge and drift with the flow; (m-r) counter-current + turbulence avoidance: a cluster in
# front of the inlet, a long filament, a group in the quiescent upper right, a loose
# conglomerate at the turning shock; (s-x) all three: clusters form and persist at the inlet,
# the turning shock and the quiescent vortex centres.
# The paper shows single runs; M = 4 here, for the spread of the occupancy numbers of
# REPRODUCTION.md (near the inlet and outlet, the quiet quarter, the turning shock), which
# read the run files (kept: ~0.6 GB each). Statistics without the Voronoi variants, every
# fourth frame (2 s).
#
#   jelly-sim sweep sweeps/exp3_behaviours.yaml --out results/exp3_behaviours
name: exp3_behaviours
paper: "Figs. 10, 11"
description: >
  Swarming in the inflow tank for the four behaviours of Fig. 11 (passive, tracer only,
  counter-current + turbulence avoidance, all three).
base: ../config/grid2_flow.yaml
grid:
  behaviour:
    passive: {eps_phi0: 0.0, eps_u0: 0.0, eps_c0: 0.0, v1: 0.0}
    tracer: {eps_phi0: 0.04, eps_u0: 0.0, eps_c0: 0.0, v1: 0.0}
    cc_ta: {eps_phi0: 0.0}
    all: {eps_phi0: 0.04}
runs: 4
duration: 7200
analysis:
  cluster_radius: 1.0
  csd_window: [3600, 7200]
  voronoi: false
  stride: 4
snapshots: [300, 600, 900, 1200, 3600, 4800]
snapshot_at_tau: false
run_files: keep
figures:
  panels: [snapshots, flow, density, timeseries]
  snapshots: {rows: behaviour, show: ["t=300", "t=600", "t=900", "t=1200", "t=3600", "t=4800"]}
  flow: {select: {behaviour: all}, time: 4800}
quick:                         # smoke variant (run by the tests): 4 tasks of 40 s
  runs: 1
  duration: 40
  snapshots: [30]
  run_files: keep
  analysis: {csd_window: [20, 40]}
