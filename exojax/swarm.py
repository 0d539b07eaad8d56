"""Particle swarms (PSO and APSO) over PID gains, as pure ``(init, update)`` functions.

PSO is Kennedy & Eberhart (1995), "Particle swarm optimization", Proc. ICNN'95. APSO is the
adaptive variant of the paper this project follows (Z-N initialisation refined by APSO for a
lower-limb exoskeleton walking between parallel bars): the inertia falls linearly to 0 while
the social coefficient rises and c1 + c2 stays 4. The paper's equations were lost from our
copy, so the schedule formulas are a reconstruction from its prose.

Shapes: G swarms (a plain batch axis), P particles, D dimensions. The paper runs one swarm
per joint kind (G = 3, D = 3 for Kp, Ki, Kd); with the sides tuned apart there is one per joint
(G = 6); a joint mode runs one swarm over all the gains (D = 9, or 18 with separate sides).

Example:
    >>> import jax, jax.numpy as jnp
    >>> config = default_swarm_config()
    >>> key, key_init = jax.random.split(jax.random.key(0))
    >>> state = init(key_init, jnp.ones((3, 3)), config)  # per joint: G = 3, D = 3
    >>> key, key_update = jax.random.split(key)
    >>> state = update(key_update, state, jnp.zeros((3, 30)), config)
    >>> state.position.shape, int(state.iteration)
    ((3, 30, 3), 1)
"""

import dataclasses
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import optax

MODES = ("per_joint", "joint", "cooperative")


@dataclasses.dataclass(frozen=True)
class SwarmConfig:
    """Fixed settings of a swarm run (hashable, so it can be a static jit argument)."""

    method: str = "apso"  # "apso" | "pso"
    particles: int = 30
    iterations: int = 150  # K
    w_max: float = 1.2  # APSO inertia at the first iteration
    c2_min: float = 1.0  # APSO social coefficient rises c2_min -> c2_max
    c2_max: float = 2.0
    c_sum: float = 4.0  # APSO: c1 = c_sum - c2, so c1 >= c2 and c1 + c2 = 4
    pso_w: float = 1.2  # PSO baseline constants (the paper's: 1.2, 2, 2)
    pso_c1: float = 2.0
    pso_c2: float = 2.0
    init_spread: float = 0.5  # sigma: x = center * (1 + sigma * (2r - 1))
    bound_scale: float = 4.0  # bounds [0, bound_scale * center]
    max_velocity: float = 0.2  # |v| <= max_velocity * (upper - lower), per dimension


def default_swarm_config() -> SwarmConfig:
    """The paper's setting: APSO, 30 particles, 150 iterations."""
    return SwarmConfig()


class SwarmState(NamedTuple):
    """What evolves during a run; a pytree for jit, vmap, scan and checkpointing."""

    position: jax.Array  # (G, P, D)
    velocity: jax.Array  # (G, P, D)
    best_position: jax.Array  # (G, P, D) personal bests
    best_fitness: jax.Array  # (G, P)
    global_position: jax.Array  # (G, D)
    global_fitness: jax.Array  # (G,)
    lower: jax.Array  # (G, D) fixed for the run
    upper: jax.Array  # (G, D) fixed for the run
    iteration: jax.Array  # () int32, index k of the iteration whose positions are in `position`


Schedule = Callable[[jax.typing.ArrayLike], jax.typing.ArrayLike]


def schedules(config: SwarmConfig) -> tuple[Schedule, Schedule, Schedule]:
    """The inertia and acceleration coefficients as optax schedules of the iteration k.

    APSO (reconstruction): with a = k / (K - 1) and b = 1 - a, w = w_max * b,
    c2 = c2_min + (c2_max - c2_min) * a and c1 = c_sum - c2. PSO: constants.

    Args:
        config: the swarm settings.

    Returns:
        ``(w, c1, c2)``, each a jit-safe ``step -> value`` callable.

    Raises:
        ValueError: for an unknown ``config.method``.
    """
    if config.method == "pso":
        return tuple(
            optax.constant_schedule(c) for c in (config.pso_w, config.pso_c1, config.pso_c2)
        )
    if config.method != "apso":
        raise ValueError(f"unknown swarm method {config.method!r}; expected 'apso' or 'pso'")
    # With K = 1 only k = 0 is used, where a = 0 for any positive span; a span of 0 would make
    # optax fall back to a constant and log about it.
    span = max(config.iterations - 1, 1)
    w = optax.linear_schedule(config.w_max, 0.0, span)
    c2 = optax.linear_schedule(config.c2_min, config.c2_max, span)
    return w, lambda k: config.c_sum - c2(k), c2


def init(key: jax.Array, center: jax.Array, config: SwarmConfig) -> SwarmState:
    """Seeds G swarms around their centres (the Z-N gains).

    Args:
        key: PRNG key.
        center: (G, D) centres; bounds are ``[0, bound_scale * center]``.
        config: the swarm settings.

    Returns:
        A state at iteration 0 with particle 0 of every swarm exactly at its centre, so the
        result is never worse than the centre, and every best still unset (+inf).

    Raises:
        ValueError: if ``config.particles`` or ``config.iterations`` is below 1.
    """
    if config.particles < 1 or config.iterations < 1:
        raise ValueError("particles and iterations must be >= 1")
    center = jnp.asarray(center, dtype=jnp.result_type(float))
    g, d = center.shape
    # min/max so a negative centre still gives a valid box; a zero centre freezes its dim.
    lower = jnp.minimum(0.0, config.bound_scale * center)
    upper = jnp.maximum(0.0, config.bound_scale * center)
    r = jax.random.uniform(key, (g, config.particles, d), dtype=center.dtype)
    x = center[:, None] * (1.0 + config.init_spread * (2.0 * r - 1.0))
    x = jnp.clip(x, lower[:, None], upper[:, None]).at[:, 0].set(center)
    inf = jnp.full((g, config.particles), jnp.inf, dtype=center.dtype)
    return SwarmState(
        position=x,
        velocity=jnp.zeros_like(x),
        best_position=x,
        best_fitness=inf,
        global_position=center,
        global_fitness=inf[:, 0],
        lower=lower,
        upper=upper,
        iteration=jnp.zeros((), jnp.int32),
    )


def update(
    key: jax.Array, state: SwarmState, fitness: jax.Array, config: SwarmConfig
) -> SwarmState:
    """Records the fitness of ``state.position`` and moves every particle once.

    Args:
        key: PRNG key.
        state: the current state.
        fitness: (G, P) fitness (lower is better) of ``state.position``; NaN and +-inf mean a
            failed rollout and are treated as +inf.
        config: the swarm settings (static under jit).

    Returns:
        The state at iteration ``state.iteration + 1``. A run of K iterations scores K sets of
        positions and calls ``update`` K times (k = 0 .. K-1, so w reaches 0 on the last).
    """
    fitness = jnp.asarray(fitness, state.best_fitness.dtype)
    # -inf too: a blown-up rollout must not pose as a perfect one.
    fitness = jnp.where(jnp.isfinite(fitness), fitness, jnp.inf)
    better = fitness < state.best_fitness
    best_position = jnp.where(better[..., None], state.position, state.best_position)
    best_fitness = jnp.where(better, fitness, state.best_fitness)

    winner = jnp.argmin(best_fitness, axis=1)
    swarms = jnp.arange(best_fitness.shape[0])
    # Strictly lower only, so ties (and an all-inf swarm) keep the incumbent.
    candidate = best_fitness[swarms, winner]
    take = candidate < state.global_fitness
    global_fitness = jnp.where(take, candidate, state.global_fitness)
    global_position = jnp.where(take[:, None], best_position[swarms, winner], state.global_position)

    w, c1, c2 = (s(state.iteration) for s in schedules(config))
    key_r1, key_r2 = jax.random.split(key)
    x = state.position
    r1 = jax.random.uniform(key_r1, x.shape, dtype=x.dtype)
    r2 = jax.random.uniform(key_r2, x.shape, dtype=x.dtype)
    v = (
        w * state.velocity
        + c1 * r1 * (best_position - x)
        + c2 * r2 * (global_position[:, None] - x)
    )
    lo, hi = state.lower[:, None], state.upper[:, None]
    v_max = config.max_velocity * (hi - lo)
    v = jnp.clip(v, -v_max, v_max)

    x = x + v
    below, above = x < lo, x > hi
    # Reflection keeps the particle's momentum inside the box; the clip only catches a step
    # longer than the box is wide (max_velocity > 1).
    x = jnp.where(below, 2.0 * lo - x, jnp.where(above, 2.0 * hi - x, x))
    x = jnp.clip(x, lo, hi)
    v = jnp.where(below | above, -v, v)

    return state._replace(
        position=x,
        velocity=v,
        best_position=best_position,
        best_fitness=best_fitness,
        global_position=global_position,
        global_fitness=global_fitness,
        iteration=state.iteration + 1,
    )


def _check_mode(mode: str) -> None:
    if mode not in MODES:
        raise ValueError(f"unknown swarm mode {mode!r}; expected one of {MODES}")


def to_gains(position: jax.Array, mode: str, context: jax.Array | None = None) -> jax.Array:
    """Maps swarm positions to one gain set per rollout.

    K gain groups (3 joint kinds, or 6 joints when the sides are tuned apart) and G swarms:
    G = K for ``"per_joint"`` and ``"cooperative"``, G = 1 over all 3 K gains for ``"joint"``.

    Args:
        position: (K, P, 3) for ``"per_joint"`` and ``"cooperative"``, (1, P, 3 K) for
            ``"joint"``.
        mode: ``"per_joint"``, ``"joint"`` or ``"cooperative"``.
        context: (K, 3), the swarms' global bests; used by ``"cooperative"`` only.

    Returns:
        (P, K, 3) gains, group x (Kp, Ki, Kd). In per-joint mode particle p of every swarm
        shares rollout p: ``gains[p, j] = position[j, p]``. In cooperative mode (K P, K, 3):
        rollout ``j * P + p`` runs the other groups at their global bests and group j at particle
        p (van den Bergh & Engelbrecht 2004, CPSO-S), so every swarm is scored with the gains its
        best will finally be used with.
    """
    _check_mode(mode)
    if mode == "per_joint":
        return jnp.swapaxes(position, 0, 1)
    if mode == "joint":
        return position[0].reshape(position.shape[1], -1, 3)
    swarms, particles = position.shape[:2]
    own = jnp.eye(swarms, dtype=bool)[:, None, :, None]  # (G, 1, group, 1): group j is swarm j's
    gains = jnp.where(own, position[:, :, None, :], context[None, None])
    return gains.reshape(swarms * particles, swarms, position.shape[2])


def to_fitness(itae: jax.Array, mode: str) -> jax.Array:
    """Maps the ITAE per group of each rollout to swarm fitness.

    Args:
        itae: (P, K) ITAE per rollout and group (joint kind or joint); (K P, K) when
            cooperative.
        mode: ``"per_joint"`` and ``"cooperative"`` (each swarm scored by its own group) or
            ``"joint"`` (the sum).

    Returns:
        (K, P) or (1, P) fitness.
    """
    _check_mode(mode)
    if mode == "per_joint":
        return jnp.swapaxes(itae, 0, 1)
    if mode == "joint":
        return jnp.sum(itae, axis=-1)[None]
    groups = itae.shape[-1]
    own = jnp.arange(groups)
    return itae.reshape(groups, -1, groups)[own, :, own]


def best_set(global_position: jax.Array, mode: str) -> jax.Array:
    """The swarms' global bests, (K, 3) or (1, 3 K), as one gain set (K, 3)."""
    _check_mode(mode)
    return global_position.reshape(-1, 3)


def uniform_position(gains: jax.Array, mode: str, particles: int):
    """(position, global_position) for which every rollout of `to_gains` runs `gains` (K, 3)."""
    center = swarm_center(gains, mode)
    return jnp.broadcast_to(
        center[:, None, :], (center.shape[0], particles, center.shape[1])
    ), center


def swarm_center(zn_gains: jax.Array, mode: str) -> jax.Array:
    """Maps a gain set (the Z-N gains) to swarm centres.

    Args:
        zn_gains: (K, 3) group x (Kp, Ki, Kd), K = 3 joint kinds or 6 joints.
        mode: ``"per_joint"``, ``"cooperative"`` or ``"joint"``.

    Returns:
        (K, 3) or, for ``"joint"``, (1, 3 K) centres for :func:`init`.
    """
    _check_mode(mode)
    zn_gains = jnp.asarray(zn_gains)
    return zn_gains.reshape(1, -1) if mode == "joint" else zn_gains
