# Calibration of the TRex sunbleak demo (trex_demo/ beside this file, the checkout's data/trex_demo;
# CC BY 4.0, see its ATTRIBUTION.md)
# from TRex's uncalibrated export units to metres of the 3 m tank.
# TRex's frame spans ~125 units across the 3 m tank (positions seen: x 2.97-119.1, y 3.06-122.0),
# so 1 unit = 3.0 m / 125 = 0.024 m. Image y points down, so y is flipped:
#   x_tank = 0.024 * x,   y_tank = 3.0 - 0.024 * y
# To show the fish in a tank of another size instead (e.g. the 30 m simulation tank), build
# Calibration.fit_extent(tracks, tank_size=30.0, margin=...) in code.
type: scale_offset
scale: 0.024
offset: [0.0, 3.0]
flip_y: true
tank_size: 3.0
units_in: trex_cm
description: TRex sunbleak 1024 (Walter & Couzin 2021), 3 m tank, uncalibrated export units to m
