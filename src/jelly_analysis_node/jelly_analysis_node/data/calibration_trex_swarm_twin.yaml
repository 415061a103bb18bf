# Calibration of the whole-swarm TRex window (trex_swarm/ beside this file; CC BY 4.0, see its
# ATTRIBUTION.md) to the coordinates of its twin, config/fit_trex_sunbleak.yaml.
# TRex units to metres as calibration_trex_demo.yaml (0.024 m per unit, image y flipped), then
# shifted by the twin's wall cell (0.75 m): the twin's tank is the 3 m tank plus one wall cell
# each side, 4.5 m in all, so
#   x_twin = 0.75 + 0.024 * x,   y_twin = 0.75 + 3.0 - 0.024 * y
type: scale_offset
scale: 0.024
offset: [0.75, 3.75]
flip_y: true
tank_size: 4.5
units_in: trex_cm
description: TRex sunbleak 1024 (Walter & Couzin 2021), 3 m tank, in the coordinates of its twin (4.5 m with walls)
