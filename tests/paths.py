"""Where the tests find the repository and the shared tracking data (a module, not a fixture:
skip marks need the paths when the tests are collected)."""

from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
#: The real tracking samples, beside the checkout (CI lays a copy of shared/ there).
SHARED_TRACKING = (REPO / ".." / "shared" / "data" / "tracking").resolve()
