# The paper's grid-1 quiescent scenario (experiment 1) as a ROS 2 parameter file for
# jelly-sim-node:
#   jelly-sim-node --ros-args --params-file config/jelly_sim_node.yaml
# The model keys are those of `jelly-sim config` (nested here, dotted as ROS parameters:
# signaling.eps_phi0). `jelly-sim run config/jelly_sim_node.yaml` reads the same file.
# Node parameters (real_time_factor, publish_rate, grid_rate, ...) are set with -p or a second
# --params-file; tank.obstacles, flow.inlets and flow.outlets are YAML strings when given
# (ROS parameter files cannot hold lists of lists or of mappings), so they are left out here.
jelly_sim_node:
  ros__parameters:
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
    bell:
      omega: 7.54
    swimming:
      v0: 0.15
      v1: 0.5
      v2: 0.6
      jv: 1.0
    repulsion:
      interaction_radius: 0.15
    noise:
      lambda_theta: 5.0
      d_theta: 0.1
    counter_current:
      eps_u0: 0.16
      s_u1: 400.0
      s_u2: 0.03
    turbulence:
      eps_c0: 0.08
      s_c1: 400.0
      s_c2: 0.005
    signaling:
      eps_phi0: 0.16
      s_phi1: 400.0
      s_phi2: 0.17
    walls:
      turning_rate: 3.141592653589793  # pi rad/s, Appendix A
    tracer:
      c_phi: 0.0083
      r_s: 1.0
      d_phi: 0.01
      gamma: 0.0
    flow:
      kind: none
      uniform_velocity: [0.0, 0.0]
      rho: 1000.0
      mu: 2.0
    output:
      interval: 0.5
