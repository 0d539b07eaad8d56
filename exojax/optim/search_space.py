"""The space the optimisers search: the box around the Z-N gains, its coordinates, reflection.

Two boxes, both per gain and centred on the Z-N value c:
- ``"log"`` (the default): ``[c * bound_low, c * bound_high]``, searched in log-gains, so that
  a step is a factor and Z-N/30 is as far from Z-N as 30 x Z-N. A gain whose Z-N value is 0
  (a Ki of 0, say) has no logarithm: it is frozen at 0, as the linear box freezes it.
- ``"linear"``: ``[0, bound_scale * c]`` searched in the gains themselves (the former box,
  kept so that runs made with it can be reproduced).

The search coordinate u of a gain x is x itself (linear) or log |x| (log); a frozen gain
(lower == upper) has u = 0. Velocities, their clamp and the reflection off the box all act on u.

Where the derivative filter's time constant is tuned with the gains (`[control]
tune_derivative_tau`), a gain set is (K, 4), Tf in the fourth column, and its Tf coordinates (every
fourth, however the set is flattened) have the box `tau_bounds` itself, not a factor of the
centre's: a time constant's range is the loop's, not Z-N's (log box only).
"""

import jax
import jax.numpy as jnp

SPACES = ("log", "linear")
# A final gain this close to a bound, relative to the bound (to the box's width for a bound of
# 0), is reported as at the bound: the optimum may lie past it.
AT_BOUND_TOLERANCE = 0.02


def tau_columns(dims: int) -> jax.Array:
    """(D,) which coordinates of gain sets (K, 4) laid out row by row are the filter's Tf."""
    return jnp.arange(dims) % 4 == 3


def bounds(
    center: jax.Array, config, tau_bounds: tuple[float, float] | None = None
) -> tuple[jax.Array, jax.Array]:
    """The box of every gain in gain units.

    Args:
        center: (..., D) centres (the Z-N gains).
        config: the swarm settings (``space``, ``bound_low``, ``bound_high``, ``bound_scale``).
        tau_bounds: (lo, hi) s, the box of the Tf coordinates (`tau_columns`), where the
            centres are gain sets (K, 4); None: no Tf coordinate.

    Returns:
        ``(lower, upper)``, each shaped as ``center``; lower == upper == 0 for a zero centre.

    Raises:
        ValueError: for an unknown ``config.space``.
    """
    center = jnp.asarray(center)
    if config.space == "linear":
        # min/max so a negative centre still gives a valid box.
        a, b = jnp.zeros_like(center), config.bound_scale * center
    elif config.space == "log":
        a, b = config.bound_low * center, config.bound_high * center
    else:
        raise ValueError(f"unknown search space {config.space!r}; expected one of {SPACES}")
    lower, upper = jnp.minimum(a, b), jnp.maximum(a, b)
    if tau_bounds is None:
        return lower, upper
    tau = tau_columns(center.shape[-1])
    low, high = (jnp.asarray(x, center.dtype) for x in tau_bounds)
    return jnp.where(tau, low, lower), jnp.where(tau, high, upper)


def _live(lower, upper):
    return lower != upper


def encode(x: jax.Array, lower: jax.Array, upper: jax.Array, space: str) -> jax.Array:
    """Gains (..., D) to search coordinates (log |x|, or x itself in the linear box)."""
    if space == "linear":
        return x
    live = _live(lower, upper)
    return jnp.where(live, jnp.log(jnp.where(live, jnp.abs(x), 1.0)), 0.0)


def decode(u: jax.Array, lower: jax.Array, upper: jax.Array, space: str) -> jax.Array:
    """Search coordinates back to gains inside [lower, upper]; a frozen gain is its bound."""
    if space == "linear":
        return jnp.clip(u, lower, upper)
    sign = jnp.sign(lower + upper)  # a log box lies on one side of 0
    # The clip takes back exp(log(bound))'s rounding past the bound.
    return jnp.clip(jnp.where(_live(lower, upper), sign * jnp.exp(u), lower), lower, upper)


def search_bounds(lower: jax.Array, upper: jax.Array, space: str) -> tuple[jax.Array, jax.Array]:
    """The box in search coordinates (0, 0 for a frozen gain of the log box)."""
    if space == "linear":
        return lower, upper
    a, b = encode(lower, lower, upper, space), encode(upper, lower, upper, space)
    return jnp.minimum(a, b), jnp.maximum(a, b)


def reflect(u: jax.Array, lo: jax.Array, hi: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Reflects search coordinates off the box; the clip only catches a step longer than the
    box is wide.

    Returns:
        ``(u inside [lo, hi], mask of the components that were reflected)``.
    """
    below, above = u < lo, u > hi
    u = jnp.where(below, 2.0 * lo - u, jnp.where(above, 2.0 * hi - u, u))
    return jnp.clip(u, lo, hi), below | above


def at_bound(
    gains, lower, upper, tolerance: float = AT_BOUND_TOLERANCE
) -> tuple[jax.Array, jax.Array]:
    """Which gains lie within ``tolerance`` of the box's lower or upper bound.

    Args:
        gains, lower, upper: (..., D) gains and their box (frozen gains are never at a bound).
        tolerance: relative to the bound, or to the box's width where the bound is 0.

    Returns:
        ``(at the lower bound, at the upper bound)``, boolean masks shaped as ``gains``.
    """
    gains, lower, upper = (jnp.asarray(a, float) for a in (gains, lower, upper))
    width = upper - lower

    def near(bound):
        scale = jnp.where(bound == 0, width, jnp.abs(bound))
        return _live(lower, upper) & (jnp.abs(gains - bound) <= tolerance * scale)

    return near(lower), near(upper)


def restart_keys(key: jax.Array, restarts: int) -> jax.Array:
    """One key per independent start: ``key`` itself for one (so that a single start draws what
    it drew before restarts existed), else ``split(key, restarts)``."""
    return key[None] if restarts == 1 else jax.random.split(key, restarts)


def by_restart(key: jax.Array, restarts: int, draw) -> jax.Array:
    """Draws for R independent starts laid out start-major along the swarm axis.

    Args:
        key: PRNG key.
        restarts: R.
        draw: ``key -> (G, ...)``, the draws of one start.

    Returns:
        (R G, ...): start r's G rows are ``draw(restart_keys(key, R)[r])``, exactly what a
        single start given that key draws.
    """
    if restarts == 1:
        return draw(key)
    out = jax.vmap(draw)(restart_keys(key, restarts))
    return out.reshape(-1, *out.shape[2:])
