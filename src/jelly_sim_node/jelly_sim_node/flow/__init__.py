"""The water agents swim in: flow snapshots (`snapshots`), the 2D Navier-Stokes solver
(`navier_stokes`), the providers the simulation reads (`providers`), flow files (`flow_file`)
and `sources.flow_source`, the provider a config asks for."""
