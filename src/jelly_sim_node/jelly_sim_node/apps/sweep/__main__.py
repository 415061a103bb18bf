"""``python -m jelly_sim_node.apps.sweep SWEEP.yaml --out DIR``: the sweep command alone."""

import sys

from jelly_sim_node.apps.sweep.command import main

if __name__ == "__main__":
    sys.exit(main())
