"""Reference paths for the tasks: minimum-jerk segments through waypoints (Flash and Hogan 1985)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

__all__ = ["minimum_jerk", "waypoint_path"]


def minimum_jerk(u):
    """Minimum-jerk profile ``10 u^3 - 15 u^4 + 6 u^5`` on ``u`` in [0, 1]."""
    u = jnp.clip(u, 0.0, 1.0)
    return 10 * u**3 - 15 * u**4 + 6 * u**5


def waypoint_path(points, durations, dt: float):
    """A path through ``points`` ``(S + 1, d)`` with minimum-jerk segments of ``durations`` ``(S,)`` s
    (rest at every waypoint), sampled every ``dt`` s: ``(T, d)``."""
    points = np.asarray(points, dtype=float)
    durations = np.asarray(durations, dtype=float)
    if points.ndim != 2 or points.shape[0] != durations.shape[0] + 1:
        raise ValueError(f"points must have shape ({durations.shape[0] + 1}, d) for {durations.shape[0]} "
                         f"durations, got {points.shape}.")
    edges = np.concatenate([[0.0], np.cumsum(durations)])
    t = np.arange(int(round(edges[-1] / dt)) + 1) * dt
    seg = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, len(durations) - 1)
    u = (t - edges[seg]) / durations[seg]
    s = np.asarray(minimum_jerk(jnp.asarray(u)))[:, None]
    return jnp.asarray(points[seg] + (points[seg + 1] - points[seg]) * s)
