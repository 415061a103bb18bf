# jelly-sim fit: the twin of the tank recorded in ../shared/data/tracking/trex_sunbleak1024/swarm_all_frames0-1999
# data: trex tracks, 2000 frames at 40.0403 fps (49.92 s), N = 894 animals seen per frame (median; 663-952)
# tank: 3 m between its walls; the twin's tank is 4.5 m with a wall cell of 0.75 m each side, so twin x, y = tank x, y + 0.75 m
# method: individual kinematics from the tracks (speed and heading dynamics by a Kalman-filter likelihood on free-swimming frames, bootstrap over animals; bell pulse from the speed spectrum; R_i from the pair correlation; wall turning from tracks near the walls)
#   heading fit used 100 animals, 410 segments, 2447 animal-seconds (100% of the observed points)
#   note: frame rate 40.04 fps from the 'time' key (1/median step)
#   note: calibrated from trex_cm to m (scale_offset); median_step/jump_threshold stay in trex_cm
#   collective parameters: not inferred (kept from --base; add --collective)
# date: 2026-12-20 00:36 UTC, jelly-twin 0.1.0; command: jelly-sim fit ../shared/data/tracking/trex_sunbleak1024/swarm_all_frames0-1999 --calibration config/calibration_trex_demo.yaml --out config/fit_trex_sunbleak.yaml --report /work/scratch/trexrel/fit_trex_sunbleak.nc --png docs/figures/fit_trex_sunbleak.png --force
# keys commented 'fitted' carry their interval; 'not identified' keys keep the base config's value
agents:
  n: 894  # from the tracks: median per frame of the animals seen (663-952)
  init_box: 2.7181630210876464  # from the tracks: extent of the first frame's animals (1-99 % quantiles)
tank:
  size: 4.5  # from the tracks: the tank's 3 m plus a wall cell each side; cell: the base config's cell (wall turning not identified)
  cells: 6  # from the tracks: the base config's cell (wall turning not identified)
  obstacles: []
run:
  dt: 0.008324940999348959
  duration: 49.92467117309571  # from the tracks: frames x 1/fps (40.0403 fps)
  seed: 0
bell:
  omega: 7.54  # not identified, kept from --base: no significant peak in the speed spectrum between 0.2 and 5 Hz (peak/background 1.61, threshold 3): no pulse the frame rate resolves
swimming:
  v0: 0.32077207392504126  # fitted, 0.3056 .. 0.3368 (95%), state-space likelihood (Kalman filter), bias-corrected, bootstrap over animals; V0 = <V> / (e^-Jv I0(Jv)), Jv the base config's
  v1: 0.5
  v2: 0.6
  jv: 1.0  # not identified, kept from --base: no significant peak in the speed spectrum between 0.2 and 5 Hz (peak/background 1.61, threshold 3): no pulse the frame rate resolves
repulsion:
  interaction_radius: 0.15  # not identified, kept from --base: no contact peak in g(r): hole level 0.748 (needs < 0.3), peak 1.33 (needs > 1.2); the animals show no short-range repulsion within max_radius
noise:
  lambda_theta: 5.0  # not identified, kept from --base: the fit ends at a bound of its range
  d_theta: 2.808799837770267  # fitted, 2.423 .. 3.255 (95%), state-space likelihood (Kalman filter), bias-corrected, bootstrap over animals; D_theta = lambda_theta^2 / tau_p with the base's lambda_theta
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
  turning_rate: 3.141592653589793  # not identified, kept from --base: only 13 passages through the turning zone along one wall (need 20)
tracer:
  c_phi: 0.0083
  r_s: 1.0
  d_phi: 0.01
  gamma: 0.0
flow:
  kind: none
  uniform_velocity: [0.0, 0.0]
  file: ''
  rho: 1000.0
  mu: 2.0
  inflow_speed: 0.1
  inlets: []
  outlets: []
  lid_speed: 0.0
  cfl: 0.5
  spinup: 0.0
output:
  interval: 0.49949645996093756
