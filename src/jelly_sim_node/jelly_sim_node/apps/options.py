"""The options every ``jelly-sim`` subcommand spells the same way: ``--quiet``, ``--out``, and
metavars by unit (``S`` seconds, ``M`` metres, ``N`` a count, ``DIR`` a folder)."""

from __future__ import annotations

import argparse


def add_quiet(parser: argparse.ArgumentParser, what: str = "no progress bar") -> None:
    """``--quiet``; ``--no-progress``, its earlier name, is still understood."""
    parser.add_argument("--quiet", action="store_true", help=what)
    parser.add_argument("--no-progress", dest="quiet", action="store_true",
                        help=argparse.SUPPRESS)
