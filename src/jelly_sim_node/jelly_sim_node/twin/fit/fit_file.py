"""FIT.yaml: the fitted twin as a complete config, valid for ``jelly-sim run`` and for
``jelly-sim-node --ros-args -p config_file:=FIT.yaml``, with a header naming the data, the
method and the date, and a comment on every key the fit decided (its interval, or why the
data do not identify it and the base's value is kept)."""

from __future__ import annotations

from pathlib import Path

import yaml

from jelly_sim_node.io.output_files import staged
from jelly_sim_node.params import from_dict
from jelly_sim_node.twin.fit.pipeline import TankFit


def header(fit: TankFit, command: str = "") -> list[str]:
    t = fit.tank
    k = fit.kinematics
    data = k.heading.data
    lines = [
        f"jelly-sim fit: the twin of the tank recorded in {fit.source}",
        (f"data: {fit.tracks_format} tracks, {round(t.duration * t.fps) + 1} frames at "
         f"{t.fps:g} fps ({t.duration:.4g} s), N = {t.animals} animals seen per frame "
         f"(median; {t.animals_range[0]}-{t.animals_range[1]})"),
        (f"tank: {t.inner_size:g} m between its walls; the twin's tank is {t.size:.4g} m with "
         f"a wall cell of {t.cell:.4g} m each side, so twin x, y = tank x, y + {t.cell:.4g} m"),
        ("method: individual kinematics from the tracks (speed and heading dynamics by a "
         "Kalman-filter likelihood on free-swimming frames, bootstrap over animals; bell "
         "pulse from the speed spectrum; R_i from the pair correlation; wall turning from "
         "tracks near the walls)"),
        (f"  heading fit used {data.animals} animals, {data.segments} segments, "
         f"{data.seconds:.0f} animal-seconds ({k.free_fraction:.0%} of the observed points)"),
        *(f"  note: {note}" for note in fit.notes),
    ]
    if fit.collective is not None:
        c = fit.collective
        lines.append(f"  collective: ABC-SMC (pyabc) of {', '.join(c.keys)}: "
                     f"{c.total_simulations} simulations in {c.generations} generations "
                     f"({c.wall_s:.0f} s); posterior medians, 90 % intervals in the comments")
    else:
        lines.append("  collective parameters: not inferred (kept from --base; add "
                     "--collective)")
    lines.append(f"date: {fit.created}, jelly-twin {fit.code_version}"
                 + (f"; command: {command}" if command else ""))
    lines.append("keys commented 'fitted' carry their interval; 'not identified' keys keep "
                 "the base config's value")
    return lines


def render(fit: TankFit, command: str = "") -> str:
    """FIT.yaml's text."""
    comments = {r.config_key: r.comment() for r in fit.rows if r.config_key}
    data = fit.config.model_dump(mode="json")
    out = [f"# {line}" for line in header(fit, command)]
    for section, values in data.items():
        out.append(f"{section}:")
        for key, value in values.items():
            text = yaml.safe_dump(value, default_flow_style=True, width=10**6).strip()
            text = text.removesuffix("\n...").removesuffix(" ...")
            note = comments.get(f"{section}.{key}")
            out.append(f"  {key}: {text}" + (f"  # {note}" if note else ""))
    return "\n".join(out) + "\n"


def write_fit_config(fit: TankFit, path: Path, command: str = "") -> Path:
    """Write FIT.yaml (complete, re-read and checked to give the fitted config back), under a
    temporary name renamed when done."""
    text = render(fit, command)
    if from_dict(yaml.safe_load(text)) != fit.config:
        raise RuntimeError("FIT.yaml does not read back as the fitted config")
    with staged({"fit": path}) as part:
        part["fit"].write_text(text)
    return path
