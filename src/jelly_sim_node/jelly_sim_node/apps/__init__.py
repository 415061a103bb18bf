"""Programs built on the library: the ``jelly-sim`` command line, sweeps on dask, the twin
demo that starts every node."""
