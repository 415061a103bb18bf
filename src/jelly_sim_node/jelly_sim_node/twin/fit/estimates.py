"""One row per quantity a fit reports: the estimate, its interval, whether the data identify
it, the method, and the config key it sets (if any). The kinematic estimators' results
become rows here, so the config writer and the report read one table."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from jelly_analysis_node.kinematics.segments import CONFIDENCE


@dataclass(frozen=True)
class ParameterEstimate:
    """An estimate with its interval at ``confidence`` (NaN when there is none).

    Not identified: ``value`` is what the fitted config uses instead (the base config's) and
    ``reason`` says why."""

    name: str  # the physics' name, spelled out
    symbol: str  # the paper's
    value: float
    low: float
    high: float
    unit: str
    identified: bool
    method: str
    config_key: str | None  # the key it sets in FIT.yaml (None: derived or diagnostic)
    confidence: float = CONFIDENCE
    reason: str = ""

    def interval_text(self) -> str:
        if not (math.isfinite(self.low) and math.isfinite(self.high)):
            return "no interval"
        return f"{self.low:.4g} .. {self.high:.4g} ({self.confidence:.0%})"

    def comment(self) -> str:
        """The FIT.yaml comment of the key this sets."""
        if not self.identified:
            return f"not identified, kept from --base: {self.reason}"
        if not (math.isfinite(self.low) and math.isfinite(self.high)):
            return f"from the tracks: {self.method}"
        return f"fitted, {self.interval_text()}, {self.method}"


def estimate(name: str, symbol: str, value: float, interval: tuple[float, float] | None,
             unit: str, method: str, config_key: str | None, *, identified: bool = True,
             reason: str = "", confidence: float = CONFIDENCE) -> ParameterEstimate:
    low, high = interval if interval is not None else (math.nan, math.nan)
    value = int(value) if isinstance(value, (int, np.integer)) else float(value)  # counts
    return ParameterEstimate(name, symbol, value, float(low), float(high), unit,
                             bool(identified), method, config_key, confidence, reason)


def not_identified(name: str, symbol: str, kept: float, unit: str, method: str,
                   config_key: str | None, reason: str) -> ParameterEstimate:
    """A quantity the data do not identify: the fitted config keeps ``kept``."""
    return estimate(name, symbol, kept, None, unit, method, config_key, identified=False,
                    reason=reason)


def config_updates(rows: list[ParameterEstimate]) -> dict[str, float]:
    """The config values of the identified rows that set a key."""
    return {r.config_key: r.value for r in rows if r.identified and r.config_key}


def rows_as_arrays(rows: list[ParameterEstimate]) -> dict[str, np.ndarray]:
    """Columns of the table, for the report (strings as object arrays)."""
    return {
        "name": np.array([r.name for r in rows], dtype=object),
        "symbol": np.array([r.symbol for r in rows], dtype=object),
        "value": np.array([r.value for r in rows]),
        "low": np.array([r.low for r in rows]),
        "high": np.array([r.high for r in rows]),
        "confidence": np.array([r.confidence for r in rows]),
        "identified": np.array([int(r.identified) for r in rows], dtype=np.int8),
        "unit": np.array([r.unit for r in rows], dtype=object),
        "method": np.array([r.method for r in rows], dtype=object),
        "config_key": np.array([r.config_key or "" for r in rows], dtype=object),
        "reason": np.array([r.reason for r in rows], dtype=object),
    }
