"""Files of runs: the NetCDF run-file layout (written as a run goes, read back)."""
