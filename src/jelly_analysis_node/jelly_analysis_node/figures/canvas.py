"""The one way a picture is made and saved: a matplotlib ``Figure`` on its own Agg canvas.

No pyplot and no backend chosen, so importing or drawing leaves a notebook's matplotlib
settings alone; the resolution is passed to every save. The sweep panels, the metrics plots
(``figures.metrics.plot_metrics``), the run snapshot and the twin demo's snapshot are all
made here.
"""

from __future__ import annotations

import textwrap
from pathlib import Path


def new_figure(width: float, height: float, layout: str = "constrained"):
    """A ``Figure`` of ``width`` x ``height`` inches (``layout``: matplotlib's layout engine,
    "constrained" or "tight")."""
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), layout=layout)


def save_figure(fig, path: str | Path, dpi: float) -> Path:
    """Render ``fig`` with the Agg canvas into the PNG ``path`` (parents made) at ``dpi``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    path = Path(path)
    FigureCanvasAgg(fig)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    return path


def suptitle(fig, text: str, fontsize: float = 9) -> None:
    """A figure title wrapped to the figure's width (long titles are not cut off)."""
    chars = max(40, int(fig.get_figwidth() * 72 / (fontsize * 0.55)))
    lines = []
    for part in text.split("\n"):
        lines += textwrap.wrap(part, chars) or [""]
    fig.suptitle("\n".join(lines), fontsize=fontsize)
