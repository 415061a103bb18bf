# Lid-driven cavity at Re = 1000: validation of the Navier-Stokes solver against
# Ghia, Ghia & Shin (1982), J. Comput. Phys. 48, 387-411, Tables I and II.
#
#   jelly-sim flow config/cavity_re1000.yaml --out cavity_re1000.nc
#
# The fluid is the interior square of (cells - 2)^2 = 64 x 64 cells inside the solid ring, edge
# L = (cells - 2) * size / cells = 1 m; the lid (north wall) moves east at 1 m/s.
# Re = rho * lid_speed * L / mu = 1 * 1 * 1 / 0.001 = 1000.
# Steady to a residual max|du/dt| L/U^2 ~ 5e-5 by 50 s. Centre-line profiles agree with Ghia to
# 0.018 (u) and 0.014 (v) of the lid speed; at 128 x 128 fluid cells
# (--set cells=130 --set size=1.015625 --set spinup=60) to 0.004 and 0.011.
agents:
  n: 16
  init_box: 0.5
tank:
  size: 1.03125   # 66 cells of 1/64 m: 64 fluid cells across
  cells: 66
tracer:
  d_phi: 0.001  # explicit diffusion needs d_phi dt / dx^2 <= 1/4 (also at cells = 130)
flow:
  kind: navier_stokes
  rho: 1.0
  mu: 0.001
  lid_speed: 1.0
  cfl: 0.9
  spinup: 50.0
