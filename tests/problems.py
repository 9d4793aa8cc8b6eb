"""Small problems shared by several test files (importable as ``problems``: pytest puts this
directory on ``sys.path``)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

import ebmbd


def point_problem(constraint=None, horizon=12, **over):
    """x_{t+1} = x_t + u_t from 0 to (3, 3): J = Σ|u|² + 10 |x_H - (3, 3)|²."""
    kw = dict(
        dynamics=lambda x, u: x + u,
        stage_cost=lambda x, u: jnp.sum(u**2),
        terminal_cost=lambda x: 10.0 * jnp.sum((x - 3.0) ** 2),
        constraint=constraint,
        x0=np.zeros(2),
        horizon=horizon,
        action_dim=2,
    )
    kw.update(over)
    return ebmbd.TrajectoryProblem(**kw)
