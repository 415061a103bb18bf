# Experiment 3 (paper Sec. "Interplay of environmental stimulus, ignorance and coherence",
# Figs. 10-12): the inflow tank on grid 2. 90 m tank, 41 x 41 cells, N = 1024 agents starting in a
# 72 m square, 7200 s, M = 4 runs; Gamma = 0 (the outlet is the only tracer sink),
# D_phi = 0.05 m^2/s, S_phi2 = 0.03, S_U2 = 0.03 m/s, S_C2 = 0.005 1/s.
#
# Flow: one inlet jet of 0.1 m/s in the north wall, the outlet in the lower right (east wall,
# lowest fluid cell), rho = 1000 kg/m^3, mu = 2 N s/m^2 (eddy viscosity; tank Re = 4500).
# The paper gives no inlet position. Default: one cell of the north wall, x = 19.8..22.0 m
# (2.2 m wide, 0.22 m^2/s), chosen so the flow shows the paper's features (its Fig. 10, "typical
# flow at 4800 s"): the jet runs south and splits the tank; left of it, a narrow strip with a
# small strong clockwise vortex; right of it, a large counter-clockwise vortex whose upper arm
# rejoins the jet near the tank centre; a quiescent upper right. The flow starts from rest with
# the agents (flow.spinup = 0); the jet crosses the tank by about 2400 s and the picture holds
# to about 7000 s, after which the counter-clockwise vortex grows to fill the tank. To start the
# agents in a developed flow instead, add e.g. --set flow.spinup=2400. Solver time step 5.4 s
# (shrunk automatically to 4.8 s as the jet forms); agents interpolate between its snapshots.
#
# The four behaviours of the paper (Fig. 11), as --set lines on this file:
#   (a-f) no directional preference, no speed response:
#         --set eps_phi0=0 --set eps_u0=0 --set eps_c0=0 --set v1=0
#   (g-l) tracer only (eps_phi0 = 0.04; no current response, no speed response):
#         --set eps_u0=0 --set eps_c0=0 --set v1=0
#   (m-r) counter-current swimming + turbulence avoidance (with the speed response), no tracer:
#         --set eps_phi0=0
#   (s-x) all three: this file as it is.
# Fig. 12 scans eps_phi0 in {0, 0.01, 0.02, 0.04, 0.08, 0.16} on (s-x): --set eps_phi0=0.08
#
# Compute the flow once and reuse it in every run (identical to solving it on the fly):
#   jelly-sim flow config/grid2_flow.yaml --duration 7200 --out grid2_flow.nc
#   jelly-sim run config/grid2_flow.yaml --set flow.kind=file --set flow.file=grid2_flow.nc ...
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
swimming:
  v0: 0.15
  v1: 0.5
  v2: 0.6
  jv: 1.0
counter_current:
  eps_u0: 0.16
  s_u1: 400.0
  s_u2: 0.03
turbulence:
  eps_c0: 0.08
  s_c1: 400.0
  s_c2: 0.005
signaling:
  eps_phi0: 0.04
  s_phi1: 400.0
  s_phi2: 0.03
tracer:
  c_phi: 0.00031
  r_s: 2.0
  deposit_cutoff: 1.0          # a closure deposits on the fluid cells within R_s (Appendix B)
  d_phi: 0.05
  gamma: 0.0
flow:
  kind: navier_stokes
  rho: 1000.0
  mu: 2.0
  inflow_speed: 0.1
  inlets:
    - {wall: north, start: 19.8, end: 22.0}
  outlets:
    - {wall: east, start: 2.2, end: 4.4}
  cfl: 0.5
  spinup: 0.0
output:
  interval: 0.5
