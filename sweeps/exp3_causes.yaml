# Experiment 3, candidate causes (REPRODUCTION.md, experiment 3): why the passive agents of
# Fig. 11a-f spread over the tank where the paper's are carried to the outlet in the lower
# right, and why no jet cluster forms at eps_phi0 = 0 (Fig. 12g). The tracer plays no part in
# either (eps_phi0 = 0: phi does not steer; the deposit cut cannot matter), so the candidates
# are the flow's: the inlet position, which the paper does not give (centred in the north wall
# instead of config/grid2_flow.yaml's x = 19.8..22.0 m), and the agents starting in a flow that
# has already developed (flow.spinup = 2400 s, the time the jet needs to cross the tank)
# instead of from rest. Compare with exp3_behaviours (the default flow) by `jelly-sim inflow`.
#
#   jelly-sim sweep sweeps/exp3_causes.yaml --out results/exp3_causes
name: exp3_causes
paper: "Figs. 11a-f, 12g"
description: >
  The passive and the tracer-blind (counter-current + turbulence avoidance) agents of the
  inflow tank, with the inlet centred and in a developed flow.
base: ../config/grid2_flow.yaml
grid:
  behaviour:
    passive: {eps_phi0: 0.0, eps_u0: 0.0, eps_c0: 0.0, v1: 0.0}
    cc_ta: {eps_phi0: 0.0}
  flow_variant:
    inlet_centred: {flow.inlets: [{wall: north, start: 43.9, end: 46.1}]}
    developed: {flow.spinup: 2400.0}
runs: 2
duration: 7200
analysis:
  cluster_radius: 1.0
  csd_window: [3600, 7200]
  voronoi: false
  stride: 4
snapshots: [1200, 3600, 4800]
snapshot_at_tau: false
run_files: keep
figures:
  panels: [snapshots, flow, density]
  snapshots: {rows: behaviour, show: ["t=1200", "t=3600", "t=4800", final]}
  flow: {select: {behaviour: cc_ta, flow_variant: inlet_centred}, time: 4800}
quick:                         # smoke variant: 4 tasks of 40 s
  runs: 1
  duration: 40
  snapshots: [30]
  analysis: {csd_window: [20, 40]}
