"""The state-space model of a swimming animal that ``heading.HeadingDynamics`` fits: its
log-likelihood by an extended Kalman filter, and its simulation (for the parametric
bootstrap that corrects the filter's bias).

Model (MODEL.md "Agents", away from walls and others in still water, no tracer)::

    dx/dt = V e(theta) + a e(theta),  dtheta/dt = L,  dL = -lambda L dt + sqrt(2 D_theta) dW
    int a dt: a random walk along the heading, diffusion D_a (the speed's fluctuations)
    observed x_k = x(t_k) + N(0, sigma^2 I) + N(0, sigma_a^2) e(theta_k)

V is the mean speed <V>; sigma is the tracker's noise and sigma_a the bell pulse's periodic
displacement about the mean-speed path, taken as white. Without D_a the path's progress along
the heading would be fixed by V alone, and the filter's second-order errors there (heading
uncertainty shortens the predicted step) would accumulate and pull V and the turning noise.

Parameters travel as one float array, `PARAMETERS` in order:
(<V>, lambda_theta, D_theta, sigma, sigma_a, D_a), lengths in the tracks' units.

Segments travel packed: positions (n_rows, 2) of every segment one after another (NaN rows:
missing frames), ``offsets`` (n_segments + 1,) the first row of each and the end.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

PARAMETERS = ("mean_speed", "lambda_theta", "d_theta", "position_noise",
              "along_heading_noise", "speed_diffusion")

# the longest step of `simulate`'s position integral (and at least two per frame interval)
_SIMULATION_STEP = 0.025  # s


@nb.njit(cache=True, fastmath=False, error_model="numpy")
def _ou_transition(lambda_theta, d_theta, dt):
    """The exact (theta, L) transition of the OU turning rate over dt: a = e^-lambda dt,
    b = theta gained per unit L, c = the interval's mean-heading lag per unit L, and the
    noise covariance (q_tt, q_tl, q_ll)."""
    a = math.exp(-lambda_theta * dt)
    b = (1.0 - a) / lambda_theta
    c = (dt - b) / lambda_theta / dt
    q_ll = d_theta / lambda_theta * (1.0 - a * a)
    q_tl = d_theta / lambda_theta ** 2 * (1.0 - a) ** 2
    q_tt = 2.0 * d_theta / lambda_theta ** 2 * (
        dt - 2.0 * (1.0 - a) / lambda_theta + (1.0 - a * a) / (2.0 * lambda_theta))
    return a, b, c, q_tt, q_tl, q_ll


# numpy's error model: a singular innovation covariance, met by the optimiser far from the
# maximum, gives a non-finite log-likelihood (which the objective rejects), not an exception
@nb.njit(cache=True, fastmath=False, error_model="numpy")
def _segment_log_likelihoods(obs, offsets, dt, parameters, n_init, out):
    """Log-likelihood of each segment into ``out`` (n_segments,), conditional on its start:
    the position of its first frame, the heading of the chord to the first observed frame
    ``n_init`` or more frames later, the turning rate stationary; the sum runs over the
    observed frames after that one. State (x, y, theta, L), its covariance P as the ten
    entries p_ik, i <= k (the filter's matrices are small and sparse: written out)."""
    speed, lambda_theta, d_theta = parameters[0], parameters[1], parameters[2]
    s2, sa2 = parameters[3] ** 2, parameters[4] ** 2
    q_along = 2.0 * parameters[5] * dt
    a, b, c, q_tt, q_tl, q_ll = _ou_transition(lambda_theta, d_theta, dt)
    step = speed * dt
    var_l = d_theta / lambda_theta
    log_2pi = math.log(2.0 * math.pi)
    for s in range(offsets.size - 1):
        j0, j1 = offsets[s], offsets[s + 1]
        r = j0 + n_init
        while r < j1 - 1 and not np.isfinite(obs[r, 0]):
            r += 1
        if r >= j1:
            r = j1 - 1
        dx, dy = obs[r, 0] - obs[j0, 0], obs[r, 1] - obs[j0, 1]
        chord = math.hypot(dx, dy)
        theta = math.atan2(dy, dx)
        x, y, turning = obs[j0, 0], obs[j0, 1], 0.0
        ex, ey = math.cos(theta), math.sin(theta)
        p00, p11, p01 = s2 + sa2 * ex * ex, s2 + sa2 * ey * ey, sa2 * ex * ey
        p02 = p03 = p12 = p13 = p23 = 0.0
        p22 = min(2.0 * (s2 + sa2) / max(chord * chord, 1e-300), 4.0) + (
            d_theta / lambda_theta ** 2 * (r - j0) * dt)
        p33 = var_l
        total = 0.0
        for j in range(j0 + 1, j1):
            # predict: the position moves along the interval's mean heading; E cos(mid) =
            # e^(-var/2) cos(mean) for a Gaussian mid (without it the heading's uncertainty
            # would shorten the predicted step and bias the speed low)
            mid = theta + c * turning
            shrink = math.exp(-0.5 * (p22 + 2.0 * c * p23 + c * c * p33))
            ux, uy = math.cos(mid), math.sin(mid)
            f02, f12 = -step * shrink * uy, step * shrink * ux  # d position / d theta
            f03, f13 = c * f02, c * f12  # d position / d L
            x += step * shrink * ux
            y += step * shrink * uy
            theta += b * turning
            turning *= a
            # G = F P (the rows the upper triangle of G F^T needs), then P = G F^T + Q
            g00 = p00 + f02 * p02 + f03 * p03
            g01 = p01 + f02 * p12 + f03 * p13
            g02 = p02 + f02 * p22 + f03 * p23
            g03 = p03 + f02 * p23 + f03 * p33
            g11 = p11 + f12 * p12 + f13 * p13
            g12 = p12 + f12 * p22 + f13 * p23
            g13 = p13 + f12 * p23 + f13 * p33
            g22 = p22 + b * p23
            g23 = p23 + b * p33
            p00 = g00 + f02 * g02 + f03 * g03 + q_along * ux * ux
            p01 = g01 + f12 * g02 + f13 * g03 + q_along * ux * uy
            p02 = g02 + b * g03
            p03 = a * g03
            p11 = g11 + f12 * g12 + f13 * g13 + q_along * uy * uy
            p12 = g12 + b * g13
            p13 = a * g13
            p22 = g22 + b * g23 + q_tt
            p23 = a * g23 + q_tl
            p33 = a * a * p33 + q_ll
            if not np.isfinite(obs[j, 0]):
                continue
            # update with the observed position: S = H P H^T + R, K = P H^T S^-1, H = [I 0];
            # sigma_a along the interval's mean heading (its end's differs by L dt / 2)
            s00 = p00 + s2 + sa2 * ux * ux
            s11 = p11 + s2 + sa2 * uy * uy
            s01 = p01 + sa2 * ux * uy
            det = s00 * s11 - s01 * s01
            i00, i11, i01 = s11 / det, s00 / det, -s01 / det
            v0, v1 = obs[j, 0] - x, obs[j, 1] - y
            if j > r:
                total += -0.5 * (v0 * (i00 * v0 + i01 * v1) + v1 * (i01 * v0 + i11 * v1)
                                 + math.log(det)) - log_2pi
            k00, k01 = p00 * i00 + p01 * i01, p00 * i01 + p01 * i11
            k10, k11 = p01 * i00 + p11 * i01, p01 * i01 + p11 * i11
            k20, k21 = p02 * i00 + p12 * i01, p02 * i01 + p12 * i11
            k30, k31 = p03 * i00 + p13 * i01, p03 * i01 + p13 * i11
            x += k00 * v0 + k01 * v1
            y += k10 * v0 + k11 * v1
            theta += k20 * v0 + k21 * v1
            turning += k30 * v0 + k31 * v1
            # P -= K H P, H P = the first two rows of P (read before they change)
            h00, h01, h02, h03, h11, h12, h13 = p00, p01, p02, p03, p11, p12, p13
            p00 -= k00 * h00 + k01 * h01
            p01 -= k00 * h01 + k01 * h11
            p02 -= k00 * h02 + k01 * h12
            p03 -= k00 * h03 + k01 * h13
            p11 -= k10 * h01 + k11 * h11
            p12 -= k10 * h02 + k11 * h12
            p13 -= k10 * h03 + k11 * h13
            p22 -= k20 * h02 + k21 * h12
            p23 -= k20 * h03 + k21 * h13
            p33 -= k30 * h03 + k31 * h13
        out[s] = total


def log_likelihoods(obs: np.ndarray, offsets: np.ndarray, dt: float, parameters: np.ndarray,
                    n_init: int, out: np.ndarray | None = None) -> np.ndarray:
    """Log-likelihood of each packed segment (n_segments,) at ``parameters`` (`PARAMETERS`),
    frame interval dt [s], conditional on each segment's first ``n_init`` frames."""
    if out is None:
        out = np.empty(offsets.size - 1)
    _segment_log_likelihoods(obs, offsets, float(dt), np.asarray(parameters, np.float64),
                             int(n_init), out)
    return out


@nb.njit(cache=True, fastmath=False)
def _simulate(observed, offsets, dt, parameters, substeps, seed, out):
    """Positions of the model into ``out`` (n_rows, 2) where ``observed``, NaN elsewhere;
    each segment from the origin with a uniform heading and a stationary turning rate."""
    np.random.seed(seed)
    speed, lambda_theta, d_theta = parameters[0], parameters[1], parameters[2]
    sigma, sigma_along = parameters[3], parameters[4]
    h = dt / substeps
    a, b, _, q_tt, q_tl, q_ll = _ou_transition(lambda_theta, d_theta, h)
    c00 = math.sqrt(q_tt)  # Cholesky factor of the (theta, L) noise
    c10 = q_tl / c00
    c11 = math.sqrt(max(q_ll - c10 * c10, 0.0))
    along = math.sqrt(2.0 * parameters[5] * h)
    for s in range(offsets.size - 1):
        x = y = 0.0
        theta = np.random.uniform(-math.pi, math.pi)
        turning = np.random.normal() * math.sqrt(d_theta / lambda_theta)
        for j in range(offsets[s], offsets[s + 1]):
            if j > offsets[s]:
                for _ in range(substeps):  # trapezoid position, exact (theta, L)
                    z0, z1 = np.random.normal(), np.random.normal()
                    theta1 = theta + b * turning + c00 * z0
                    turning = a * turning + c10 * z0 + c11 * z1
                    push = 0.5 * (h * speed + along * np.random.normal())
                    x += push * (math.cos(theta) + math.cos(theta1))
                    y += push * (math.sin(theta) + math.sin(theta1))
                    theta = theta1
            if observed[j]:
                e = sigma_along * np.random.normal()
                out[j, 0] = x + sigma * np.random.normal() + e * math.cos(theta)
                out[j, 1] = y + sigma * np.random.normal() + e * math.sin(theta)
            else:
                out[j, 0] = out[j, 1] = np.nan


def simulate(observed: np.ndarray, offsets: np.ndarray, dt: float, parameters: np.ndarray,
             seed: int) -> np.ndarray:
    """Packed positions (n_rows, 2) of the model at ``parameters`` (`PARAMETERS`) with the
    segment layout ``offsets`` and the observed frames ``observed`` (n_rows,) of a
    recording (its gaps, NaN), frame interval dt [s]; ``seed`` makes it reproducible."""
    out = np.empty((observed.size, 2))
    substeps = max(2, math.ceil(dt / _SIMULATION_STEP - 1e-9))
    _simulate(np.asarray(observed, np.bool_), np.asarray(offsets, np.int64), float(dt),
              np.asarray(parameters, np.float64), substeps, int(seed), out)
    return out
