"""The individual parameters of a tank's animals, from its tracks, as estimate rows: the wall
turning, the interaction radius, the bell pulse, and the speed and heading dynamics of the
animals while they swim free of walls and of each other (the state-space model's scope).

Order: the wall turning and the interaction radius first (they say which frames are free
swimming), the pulse next (its J_v turns the mean speed into V0), the heading dynamics last.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from scipy import special
from scipy.spatial import cKDTree

from jelly_analysis_node.kinematics.contacts import ContactEstimate, InteractionRadius
from jelly_analysis_node.kinematics.heading import Estimate, HeadingDynamics, HeadingFit
from jelly_analysis_node.kinematics.pulse import BellPulse, PulseEstimate
from jelly_analysis_node.kinematics.walls import WallTurning, WallTurningEstimate, wall_distances
from jelly_analysis_node.tracking.tracks import Tracks
from jelly_sim_node.params import Config
from jelly_sim_node.twin.fit.estimates import ParameterEstimate, estimate, not_identified
from jelly_sim_node.twin.fit.tank import measurement_geometry, shifted

#: Frames per second the pair correlation reads (pairs of nearby frames repeat each other).
CONTACT_FPS = 4.0
#: Largest pair distance of the pair correlation, as a fraction of the tank [1].
CONTACT_RANGE = 0.2
#: Free swimming: farther than this many interaction radii from every other animal.
CONTACT_MARGIN = 3.0
#: Free swimming: farther from the walls than the onset distance plus this many seconds of
#: swimming (the heading window of the wall estimate). The onset distance is the estimate's,
#: or where the data do not identify it the one the twin keeps (the base's dx / 2): wall turns
#: left in the heading data shorten tau_p (by a third in 20 s of 40 agents in the 30 m tank).
WALL_MARGIN_SECONDS = 1.0
#: Longest gap the heading fit bridges, in frames: across longer ones trackers swap ids
#: without a jump the switch test can see (a jump over a long gap looks like swimming).
MAX_GAP_FRAMES = 2
#: Fewer free points than this fraction: the heading fit takes every point (and says so).
MIN_FREE_FRACTION = 0.1


@dataclass(frozen=True)
class KinematicsFit:
    """The estimators' own results (for the report) and the rows they give."""

    walls: WallTurningEstimate
    contacts: ContactEstimate
    pulse: PulseEstimate | None  # None: not fitted (the base's pulse held)
    heading: HeadingFit
    free_fraction: float  # of the observed points the heading fit used
    rows: list[ParameterEstimate]
    notes: list[str]


def every_nth_frame(tracks: Tracks, fps: float) -> Tracks:
    """``tracks`` thinned to about ``fps`` frames per second (all of them if slower)."""
    step = max(1, int(tracks.fps // fps))
    if step == 1:
        return tracks
    return replace(tracks, frames=np.arange(tracks.frames[::step].size),
                   time=tracks.time[::step], positions=tracks.positions[::step],
                   fps=tracks.fps / step)


def free_swimming(tracks: Tracks, wall_margin: float, contact_margin: float,
                  inner_size: float) -> Tracks:
    """``tracks`` (walls at 0 and ``inner_size``) with the points within ``wall_margin`` of a
    wall, or within ``contact_margin`` of another animal, set missing (gaps the segments
    split at)."""
    pos = np.array(tracks.positions, dtype=np.float64)
    seen = np.isfinite(pos[..., 0])
    near = np.zeros(seen.shape, bool)
    if wall_margin > 0:  # one query for every point: the wall does not move
        geometry, shift = measurement_geometry(inner_size)
        near[seen] = wall_distances(pos[seen] + shift, geometry)[0] < wall_margin
    if contact_margin > 0:
        for k in range(pos.shape[0]):
            ids = np.nonzero(seen[k])[0]
            if ids.size > 1:
                dist, _ = cKDTree(pos[k, ids]).query(pos[k, ids], k=2)
                near[k, ids] |= dist[:, 1] < contact_margin
    pos[near] = np.nan
    return replace(tracks, positions=pos)


def fit_kinematics(tracks: Tracks, inner_size: float, base: Config, *, seed: int = 0,
                   n_bootstrap: int = 20, fit_pulse: bool = True,
                   log: Callable[[str], None] = print) -> KinematicsFit:
    """Every individual estimate of ``tracks`` (tank metres, walls at 0 and ``inner_size``);
    what the data do not identify keeps ``base``'s value, with the reason. Without
    ``fit_pulse`` the base's bell pulse is held, and V0 follows from the base's J_v (a twin
    that keeps its pulse needs the V0 of that pulse)."""
    geometry, shift = measurement_geometry(inner_size)
    log("wall turning ...")
    walls = WallTurning(geometry, max_distance=0.4 * inner_size, seed=seed,
                        n_bootstrap=10 * n_bootstrap).compute(shifted(tracks, shift)).result
    log("interaction radius ...")
    contacts = InteractionRadius(max_radius=CONTACT_RANGE * inner_size, seed=seed,
                                 n_bootstrap=10 * n_bootstrap).compute(
        every_nth_frame(tracks, CONTACT_FPS)).result
    pulse = None
    if fit_pulse:
        log("bell pulse ...")
        pulse = BellPulse(seed=seed, n_bootstrap=10 * n_bootstrap).compute(tracks).result
    jv = pulse.jv if pulse is not None and pulse.jv_identified else base.swimming.jv
    speed = walls.mean_speed if math.isfinite(walls.mean_speed) else 0.0
    free = free_swimming(
        tracks, (walls.onset_distance if walls.identified else base_onset_distance(base))
        + WALL_MARGIN_SECONDS * speed,
        CONTACT_MARGIN * contacts.interaction_radius if contacts.identified else 0.0,
        inner_size)
    seen = np.isfinite(tracks.positions[..., 0]).sum()
    free_fraction = float(np.isfinite(free.positions[..., 0]).sum() / max(seen, 1))
    notes = []
    if free_fraction < MIN_FREE_FRACTION:
        notes.append(f"only {free_fraction:.0%} of the points are free of walls and others: "
                     "the heading dynamics are fitted to every point, effective values that "
                     "include the animals' interactions")
        free, free_fraction = tracks, 1.0
    log(f"speed and heading dynamics ({free_fraction:.0%} of the points) ...")
    heading = HeadingDynamics(jv=jv, n_bootstrap=n_bootstrap, per_animal=False, seed=seed,
                              max_gap_seconds=MAX_GAP_FRAMES / tracks.fps).compute(free).result
    rows = (_heading_rows(heading, pulse, base, tracks.fps) + _pulse_rows(pulse, base)
            + [_contact_row(contacts, base)] + _wall_rows(walls, base))
    return KinematicsFit(walls, contacts, pulse, heading, free_fraction, rows, notes)


def base_onset_distance(base: Config) -> float:
    """The wall-turning onset distance of ``base``'s tank: dx / 2 (see `tank`)."""
    return base.tank.size / base.tank.cells / 2


def _interval(e) -> tuple[float, float]:
    return (e.low, e.high)


def _heading_rows(h: HeadingFit, pulse: PulseEstimate | None, base: Config,
                  fps: float) -> list[ParameterEstimate]:
    method = "state-space likelihood (Kalman filter), bias-corrected, bootstrap over animals"
    fitted_jv = pulse is not None and pulse.jv_identified
    jv_source = "fitted (its interval included)" if fitted_jv else "the base config's"
    why = "; ".join(n for n in h.notes if n.startswith("not identified")) or (
        "the fit ends at a bound of its range")

    def row(name, symbol, e, unit, key, kept, extra=""):
        if not math.isfinite(e.value):  # the estimator's verdict: not identified
            return not_identified(name, symbol, kept, unit, method, key, why)
        return estimate(name, symbol, e.value, _interval(e), unit, method + extra, key)

    base_tau = base.noise.lambda_theta ** 2 / base.noise.d_theta
    rows = [row("swimming speed", "V0", _with_jv_uncertainty(h.swimming_speed, pulse), "m/s",
                "swimming.v0", base.swimming.v0, f"; V0 = <V> / (e^-Jv I0(Jv)), Jv {jv_source}"),
            row("mean speed", "<V>", h.mean_speed, "m/s", None,
                base.swimming.v0 * float(special.i0e(base.swimming.jv)))]
    tau = h.persistence_time
    lam_value = h.lambda_theta.value
    if math.isfinite(tau.value) and not (math.isfinite(lam_value) and lam_value <= fps / 2):
        # the turning rate decorrelates too fast for the frame rate (or at the fit's bound):
        # only tau_p = lambda^2 / D_theta is seen; the base's lambda_theta is kept and
        # D_theta keeps the fitted tau_p
        lam = base.noise.lambda_theta
        reason = (f"{lam_value:.3g} 1/s, faster than the frame rate resolves (> fps/2 = "
                  f"{fps / 2:g} 1/s)" if math.isfinite(lam_value) else why)
        rows += [
            not_identified("turning-rate damping", "lambda_theta", lam, "1/s", method,
                           "noise.lambda_theta", reason),
            estimate("turning-rate noise", "D_theta", lam ** 2 / tau.value,
                     (lam ** 2 / tau.high, lam ** 2 / tau.low), "rad^2/s^3",
                     f"{method}; D_theta = lambda_theta^2 / tau_p with the base's "
                     "lambda_theta", "noise.d_theta"),
        ]
    else:
        rows += [row("turning-rate damping", "lambda_theta", h.lambda_theta, "1/s",
                     "noise.lambda_theta", base.noise.lambda_theta),
                 row("turning-rate noise", "D_theta", h.d_theta, "rad^2/s^3", "noise.d_theta",
                     base.noise.d_theta)]
    return rows + [
        row("heading persistence time", "tau_p", tau, "s", None, base_tau,
            "; tau_p = lambda^2 / D_theta"),
        row("tracker position noise", "sigma", h.position_noise, "m", None, math.nan),
    ]


def _with_jv_uncertainty(v0: Estimate, pulse: PulseEstimate | None) -> Estimate:
    """V0 = <V> / (e^-Jv I0(Jv)) with a fitted Jv: its interval also carries Jv's, each side's
    relative half-width of <V> and of the profile mean e^-Jv I0(Jv) added in quadrature (in
    logs; the speed spectrum and the heading fit are independent estimates)."""
    if pulse is None:
        return v0
    low, high = pulse.jv_interval
    if not (pulse.jv_identified and math.isfinite(v0.low) and math.isfinite(low)
            and math.isfinite(high)):
        return v0
    log_profile = lambda jv: math.log(special.i0e(jv))  # falls with Jv: V0 rises with it
    below = log_profile(low) - log_profile(pulse.jv)
    above = log_profile(pulse.jv) - log_profile(high)
    log_v0 = math.log(v0.value)
    return Estimate(v0.value, math.exp(log_v0 - math.hypot(log_v0 - math.log(v0.low), below)),
                    math.exp(log_v0 + math.hypot(math.log(v0.high) - log_v0, above)))


def _pulse_rows(p: PulseEstimate | None, base: Config) -> list[ParameterEstimate]:
    method = "peak of the pooled speed spectrum, bootstrap over animals"
    if p is None:
        return [not_identified(name, symbol, kept, unit, method, key,
                               "not fitted: the base's pulse is held")
                for name, symbol, unit, key, kept in (
                    ("bell pulse frequency", "Omega", "rad/s", "bell.omega", base.bell.omega),
                    ("bell pulse shape", "J_v", "1", "swimming.jv", base.swimming.jv))]
    rows = []
    for name, symbol, unit, key, value, interval, ok, kept in (
            ("bell pulse frequency", "Omega", "rad/s", "bell.omega", p.omega,
             p.omega_interval, p.omega_identified, base.bell.omega),
            ("bell pulse shape", "J_v", "1", "swimming.jv", p.jv, p.jv_interval,
             p.jv_identified, base.swimming.jv)):
        rows.append(estimate(name, symbol, value, interval, unit, method, key) if ok else
                    not_identified(name, symbol, kept, unit, method, key, p.reason))
    return rows


def _contact_row(c: ContactEstimate, base: Config) -> ParameterEstimate:
    method = "steepest fall of the pair correlation g(r) beyond its contact peak"
    if c.identified:
        return estimate("interaction radius", "R_i", c.interaction_radius, c.interval, "m",
                        method, "repulsion.interaction_radius")
    return not_identified("interaction radius", "R_i", base.repulsion.interaction_radius,
                          "m", method, "repulsion.interaction_radius", c.reason)


def _wall_rows(w: WallTurningEstimate, base: Config) -> list[ParameterEstimate]:
    onset_method = ("the turning rate against the share of its window closer than d* "
                    "to a wall")
    rate_method = ("passages through the turning zone (tan(psi_in/2) tan(chi_out/2) = "
                   "e^(-kappa T))")
    if not w.identified:
        return [not_identified("wall-turning onset distance", "d*",
                               base_onset_distance(base), "m", onset_method,
                               None, w.reason),
                not_identified("wall turning rate", "kappa", base.walls.turning_rate, "rad/s",
                               rate_method, "walls.turning_rate", w.reason)]
    rows = [estimate("wall-turning onset distance", "d*", w.onset_distance, w.onset_interval,
                     "m", f"{onset_method}; sets tank.cells (dx = 2 d*)", None)]
    if math.isfinite(w.turning_rate):
        rows.append(estimate("wall turning rate", "kappa", w.turning_rate, w.turning_interval,
                             "rad/s", rate_method, "walls.turning_rate"))
    else:
        rows.append(not_identified("wall turning rate", "kappa", base.walls.turning_rate,
                                   "rad/s", rate_method, "walls.turning_rate", w.reason))
    return rows
