"""The DDPM noise schedule used by the reverse process.

Paper symbols (Algorithm 1) and code names:

=========================  ===========================================
paper                      code
=========================  ===========================================
S                          ``num_steps``
β_i, i = 0..S-1            ``NoiseSchedule.betas[i]`` (linear, ``beta_start`` .. ``beta_end``)
α_i = 1 - β_i              ``NoiseSchedule.alphas[i]``
ᾱ_i = ∏_{j<=i} α_j         ``NoiseSchedule.alpha_bars[i]``
=========================  ===========================================

Reverse step ``s = S, ..., 1`` samples with ᾱ_{s-1}, i.e. ``alpha_bars[s - 1]``.
We index reverse steps by ``k = S - s = 0, ..., S-1`` (``k = 0`` is the first,
noisiest step), so step ``k`` uses ``alpha_bars[S - 1 - k]``.

Deviation from the paper's text: §V says β_S = 0.02; the authors' code and
this library default to ``beta_end = 1e-2``. Both are configurable.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp


class NoiseSchedule(NamedTuple):
    """Linear-β DDPM schedule; every field has shape ``(num_steps,)``."""

    betas: jnp.ndarray
    alphas: jnp.ndarray
    alpha_bars: jnp.ndarray


def noise_schedule(num_steps: int, beta_start: float, beta_end: float) -> NoiseSchedule:
    """Return the linear β schedule β_0..β_{S-1} and its α, ᾱ."""
    betas = jnp.linspace(beta_start, beta_end, num_steps)
    alphas = 1.0 - betas
    return NoiseSchedule(betas, alphas, jnp.cumprod(alphas))


def step_alpha_bar(schedule: NoiseSchedule, k) -> jnp.ndarray:
    """ᾱ_{s-1} for reverse step ``k = S - s`` (0 = first step)."""
    num_steps = schedule.alpha_bars.shape[0]
    return schedule.alpha_bars[num_steps - 1 - k]


def progress(k, num_steps: int) -> jnp.ndarray:
    """Fraction of the reverse process done at step ``k``: 0 at the first step, 1 at the last.

    Deviation from the authors' code, which uses ``k / S`` and so never reaches 1:
    we use ``k / (S - 1)`` so that offsets that vanish at progress 1 are exactly 0
    on the final step, as Algorithm 1's c_0 = 0 requires. With ``num_steps = 1`` the
    only step is the last one, so its progress is 1.
    """
    if num_steps <= 1:
        return jnp.ones_like(jnp.asarray(k, jnp.float32))
    # clipped: in float32, k * (1 / (S-1)) can round to 1 + ulp on the last step
    return jnp.minimum(jnp.asarray(k, jnp.float32) / (num_steps - 1), 1.0)
