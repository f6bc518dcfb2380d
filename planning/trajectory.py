"""Joint trajectories through waypoints within velocity and acceleration limits.

Each segment is a straight line in joint space timed by the fastest rest-to-rest profile the
limits allow: constant acceleration, cruise at the limiting joint's top speed, constant
deceleration (a triangle when the move is too short to reach it). The profile is piecewise
quadratic, so a cubic Hermite through its phase boundaries reproduces it exactly; the limits
hold by construction and are checked in the tests.
``path_trajectory`` moves through many close waypoints (a straight-line Cartesian move)
without stopping at each: one rest-to-rest time scaling along the path, stretched until
sampled speeds and accelerations are within the limits.
"""

from __future__ import annotations

import numpy as np
from pydrake.trajectories import PiecewisePolynomial

SAFETY = 0.999  # of each limit: numerical slack for the checks at the phase boundaries


def _rates(dq: np.ndarray, v_max: np.ndarray, a_max: np.ndarray) -> tuple[float, float]:
    """(top speed, top acceleration) of the path parameter s in [0, 1] for a move ``dq``."""
    dq = np.abs(np.asarray(dq, dtype=float))
    moving = dq > 1e-12
    if not moving.any():
        return np.inf, np.inf
    return (float(np.min(np.asarray(v_max)[moving] / dq[moving])),
            float(np.min(np.asarray(a_max)[moving] / dq[moving])))


def segment_duration(dq: np.ndarray, v_max: np.ndarray, a_max: np.ndarray,
                     min_duration: float = 0.1) -> float:
    """Shortest rest-to-rest duration within the limits for displacement ``dq``."""
    V, A = _rates(dq, v_max, a_max)
    if not np.isfinite(V):
        return min_duration
    T = 2.0 * np.sqrt(1.0 / A) if V * V >= A else 1.0 / V + V / A
    return float(max(T, min_duration))


def _profile(T: float, V: float, A: float) -> tuple[list[float], list[float], list[float]]:
    """(times, s, ds/dt) at the phase boundaries of the rest-to-rest profile of duration T
    (stretched profiles keep the same shape: acceleration and speed scale down)."""
    if not np.isfinite(V) or V * V >= A * 1.0 or T > segment_duration([1.0], [V], [A], 0.0):
        # triangle with the duration T: accelerate for T/2 at 4/T^2
        return [0.0, 0.5 * T, T], [0.0, 0.5, 1.0], [0.0, 2.0 / T, 0.0]
    t_a = V / A
    s_a = 0.5 * A * t_a * t_a
    return [0.0, t_a, T - t_a, T], [0.0, s_a, 1.0 - s_a, 1.0], [0.0, V, V, 0.0]


def joint_trajectory(waypoints: list[np.ndarray], v_max: np.ndarray, a_max: np.ndarray,
                     t0: float = 0.0, speed_scale: float = 1.0,
                     dwell: float = 0.0) -> PiecewisePolynomial:
    """A rest-to-rest trajectory through ``waypoints`` starting at ``t0``: each segment a
    straight line at the fastest profile within the limits (see the module docstring).

    ``speed_scale`` (0, 1] slows every segment; ``dwell`` holds each waypoint for that long.
    """
    if len(waypoints) < 2:
        waypoints = [waypoints[0], waypoints[0]]
    v = np.asarray(v_max) * speed_scale * SAFETY
    a = np.asarray(a_max) * speed_scale**2 * SAFETY
    times, knots, rates = [t0], [np.asarray(waypoints[0], dtype=float)], [np.zeros(
        len(waypoints[0]))]
    for q in waypoints[1:]:
        q = np.asarray(q, dtype=float)
        q0, start = knots[-1], times[-1]
        dq = q - q0
        V, A = _rates(dq, v, a)
        T = segment_duration(dq, v, a)
        for ts, s, ds in list(zip(*_profile(T, V, A), strict=True))[1:]:
            times.append(start + ts)
            knots.append(q0 + s * dq)
            rates.append(ds * dq)
        if dwell > 0:
            times.append(times[-1] + dwell)
            knots.append(q)
            rates.append(np.zeros_like(q))
    return PiecewisePolynomial.CubicHermite(np.asarray(times), np.column_stack(knots),
                                            np.column_stack(rates))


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
