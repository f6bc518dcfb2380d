"""Joint trajectories through waypoints within velocity and acceleration limits.

Each segment is a cubic Hermite with zero velocity at both ends; its duration is the
smallest that keeps every joint within limits (peak speed 1.5 dq/T, peak acceleration
6 dq/T^2), so the limits hold by construction and are checked in the tests.
``path_trajectory`` moves through many close waypoints (a straight-line Cartesian move)
without stopping at each: one rest-to-rest time scaling along the path, stretched until
sampled speeds and accelerations are within the limits.
"""

from __future__ import annotations

import numpy as np
from pydrake.trajectories import PiecewisePolynomial


def segment_duration(dq: np.ndarray, v_max: np.ndarray, a_max: np.ndarray,
                     min_duration: float = 0.1) -> float:
    """Shortest rest-to-rest cubic duration that respects the limits for displacement ``dq``."""
    dq = np.abs(np.asarray(dq, dtype=float))
    t_v = np.max(1.5 * dq / np.asarray(v_max))
    t_a = np.max(np.sqrt(6.0 * dq / np.asarray(a_max)))
    return float(max(t_v, t_a, min_duration))


def joint_trajectory(waypoints: list[np.ndarray], v_max: np.ndarray, a_max: np.ndarray,
                     t0: float = 0.0, speed_scale: float = 1.0,
                     dwell: float = 0.0) -> PiecewisePolynomial:
    """A rest-to-rest piecewise-cubic trajectory through ``waypoints`` starting at ``t0``.

    ``speed_scale`` (0, 1] slows every segment; ``dwell`` holds each waypoint for that long.
    """
    if len(waypoints) < 2:
        waypoints = [waypoints[0], waypoints[0]]
    v = np.asarray(v_max) * speed_scale
    a = np.asarray(a_max) * speed_scale**2
    breaks, samples = [t0], [np.asarray(waypoints[0], dtype=float)]
    for q in waypoints[1:]:
        q = np.asarray(q, dtype=float)
        breaks.append(breaks[-1] + segment_duration(q - samples[-1], v, a))
        samples.append(q)
        if dwell > 0:
            breaks.append(breaks[-1] + dwell)
            samples.append(q)
    knots = np.column_stack(samples)
    return PiecewisePolynomial.CubicHermite(np.asarray(breaks), knots, np.zeros_like(knots))


def sample_configurations(traj: PiecewisePolynomial, spacing: float = 0.05) -> np.ndarray:
    """Configurations along ``traj`` every ``spacing`` seconds (rows), ends included."""
    n = max(2, int(np.ceil((traj.end_time() - traj.start_time()) / spacing)) + 1)
    times = np.linspace(traj.start_time(), traj.end_time(), n)
    return np.array([traj.value(t).ravel() for t in times])


def _limits_hold(traj: PiecewisePolynomial, v: np.ndarray, a: np.ndarray,
                 samples: int = 200) -> bool:
    times = np.linspace(traj.start_time(), traj.end_time(), samples)
    vel = np.abs(np.column_stack([traj.EvalDerivative(t, 1) for t in times]))
    acc = np.abs(np.column_stack([traj.EvalDerivative(t, 2) for t in times]))
    return bool(np.all(vel <= 0.98 * v[:, None]) and np.all(acc <= 0.98 * a[:, None]))


def path_trajectory(waypoints: list[np.ndarray], v_max: np.ndarray, a_max: np.ndarray,
                    t0: float = 0.0, speed_scale: float = 1.0) -> PiecewisePolynomial:
    """Rest-to-rest through all ``waypoints`` (no stops in between), starting at ``t0``.

    The path is parameterised by normalised chord length c in [0, 1] and timed with the cubic
    c(t) = 3 tau^2 - 2 tau^3; knots are cubic Hermite with the path's slope times c'(t).
    """
    q = np.asarray(waypoints, dtype=float)
    if len(q) <= 2:
        return joint_trajectory(list(q), v_max, a_max, t0, speed_scale)
    v = np.asarray(v_max) * speed_scale
    a = np.asarray(a_max) * speed_scale**2
    chord = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(q, axis=0), axis=1))])
    c = chord / max(chord[-1], 1e-12)
    slope = np.gradient(q, c, axis=0)
    tau = np.linspace(0.0, 1.0, 1001)
    tau_at = np.interp(c, 3 * tau**2 - 2 * tau**3, tau)  # invert c(tau) at the knots
    peak = np.max(np.abs(slope), axis=0)
    T = float(max(np.max(1.5 * peak / v), np.max(np.sqrt(6.0 * peak / a)), 0.1))
    for _ in range(30):
        rate = 6 * tau_at * (1 - tau_at) / T  # dc/dt at the knots
        traj = PiecewisePolynomial.CubicHermite(t0 + T * tau_at, q.T, (slope * rate[:, None]).T)
        if _limits_hold(traj, v, a):
            break
        T *= 1.1
    return traj
