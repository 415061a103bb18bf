"""Where the tests find the repository and the shared tracking data (a module, not a fixture:
skip marks need the paths when the tests are collected)."""

import os
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
#: The real tracking samples, beside the checkout (CI lays a copy of shared/ there).
#: JELLY_TRACKING_DATA names another copy (a worktree whose parent has no shared/).
SHARED_TRACKING = Path(os.environ.get("JELLY_TRACKING_DATA",
                                      REPO / ".." / "shared" / "data" / "tracking")).resolve()
