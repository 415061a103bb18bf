"""The fit report, REPORT.nc: every estimate with its interval, the method, the data used and
the diagnostics; groups ``pair_correlation`` (the R_i fit's g(r)), ``quality`` (observed
and twin statistics, one distance per statistic) and ``collective`` (the ABC posterior).
Written under a temporary name and renamed when complete."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import numpy as np
import xarray as xr

from jelly_sim_node.io.output_files import staged
from jelly_sim_node.twin.fit.estimates import rows_as_arrays
from jelly_sim_node.twin.fit.pipeline import TankFit


def _attrs(prefix: str, values: dict) -> dict:
    out = {}
    for key, value in values.items():
        if isinstance(value, bool):
            value = int(value)
        if isinstance(value, (int, float, str, np.integer, np.floating)):
            out[f"{prefix}{key}"] = value
        elif isinstance(value, tuple) and all(isinstance(v, (int, float)) for v in value):
            out[f"{prefix}{key}"] = np.array(value, dtype=np.float64)
    return out


def estimates_dataset(fit: TankFit, command: str = "") -> xr.Dataset:
    """The table of estimates (dimension ``estimate``) with the fit's diagnostics as attrs."""
    cols = rows_as_arrays(fit.rows)
    names = [f"{s or n}" for s, n in zip(cols.pop("symbol"), cols["name"])]
    ds = xr.Dataset({k: ("estimate", v) for k, v in cols.items()},
                    coords={"estimate": np.array(names, dtype=object)})
    k = fit.kinematics
    ds.attrs.update({
        "title": f"jelly-sim fit of {fit.source}", "source": fit.source,
        "tracks_format": fit.tracks_format, "created": fit.created,
        "code_version": fit.code_version, "history": command,
        "wall_time_s": fit.wall_time, "free_swimming_fraction": k.free_fraction,
        "fitted_config": fit.config.to_json(), "base_config": fit.base.to_json(),
        "notes": "\n".join(fit.notes),
    })
    ds.attrs.update(_attrs("tank_", {key: v for key, v in asdict(fit.tank).items()}))
    ds.attrs.update(_attrs("heading_data_", k.heading.data.summary()))
    ds.attrs.update(_attrs("heading_", {
        "log_likelihood": k.heading.log_likelihood, "converged": k.heading.converged,
        "bootstrap_replicates": k.heading.bootstrap_replicates,
        "bootstrap_converged": k.heading.bootstrap_converged, "jv_used": k.heading.jv}))
    for prefix, result in (("walls_", k.walls), ("pulse_", k.pulse)):
        ds.attrs.update(_attrs(prefix, asdict(result)))
    ds.attrs.update(_attrs("contacts_", {key: v for key, v in asdict(k.contacts).items()
                                         if key not in ("radii", "pair_correlation")}))
    return ds


def write_report(fit: TankFit, path: Path, command: str = "") -> Path:
    with staged({"report": path}) as part:
        _write_report(fit, part["report"], command)
    return path


def _write_report(fit: TankFit, tmp: Path, command: str) -> None:
    estimates_dataset(fit, command).to_netcdf(tmp, mode="w")
    c = fit.kinematics.contacts
    xr.Dataset({"pair_correlation": ("r", c.pair_correlation)},
               coords={"r": ("r", c.radii, {"units": "m"})},
               attrs={"long_name": "pair correlation g(r), 1 = far level, smoothed"}
               ).to_netcdf(tmp, mode="a", group="pair_correlation")
    if fit.quality is not None:
        fit.quality.to_dataset().to_netcdf(tmp, mode="a", group="quality")
    if fit.collective is not None:
        fit.collective.to_dataset().to_netcdf(tmp, mode="a", group="collective")
