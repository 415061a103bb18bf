"""The water agents swim in: flow snapshots and steady flows, the 2D Navier-Stokes solver,
flow files, and `sources.flow_source`, the flow a config asks for."""
