"""Particle swarms (PSO, APSO, SPSO) and CMA-ES over PID gains, as pure ``(init, update)``.

PSO is Kennedy & Eberhart (1995), "Particle swarm optimization", Proc. ICNN'95. APSO is the
adaptive variant of the paper this project follows (Z-N initialisation refined by APSO for a
lower-limb exoskeleton walking between parallel bars): the inertia falls linearly to 0 while
the social coefficient rises and c1 + c2 stays 4. The paper's equations were lost from our
copy, so the schedule formulas are a reconstruction from its prose. SPSO is the standard
constriction PSO of Clerc & Kennedy (2002), "The particle swarm - explosion, stability, and
convergence in a multidimensional complex space", IEEE TEVC 6(1): w = 0.7298, c1 = c2 =
1.49618, constant. ``"cmaes"`` dispatches to `exojax.optim.cmaes`, whose state has the same leading
fields (position, global_position, global_fitness, lower, upper, iteration).

Every method searches the box of `exojax.optim.search_space` (log-gains by default). With
``restarts`` R > 1 the state holds R independent starts of the G swarms, start-major along
the swarm axis (R G swarms); :func:`to_gains`, :func:`to_fitness` and :func:`best_set` take R
to lay the rollouts out and keep the best start of every group.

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

from exojax.optim import search_space

MODES = ("per_joint", "joint", "cooperative")
# The swarms, whose coefficients `schedules` gives, and every method `init`/`update` run.
SWARM_METHODS = ("apso", "pso", "spso")
METHODS = (*SWARM_METHODS, "cmaes")


@dataclasses.dataclass(frozen=True)
class SwarmConfig:
    """Fixed settings of a swarm run (hashable, so it can be a static jit argument)."""

    method: str = "apso"  # one of METHODS
    particles: int = 30
    iterations: int = 150  # K
    w_max: float = 1.2  # APSO inertia at the first iteration
    c2_min: float = 1.0  # APSO social coefficient rises c2_min -> c2_max
    c2_max: float = 2.0
    c_sum: float = 4.0  # APSO: c1 = c_sum - c2, so c1 >= c2 and c1 + c2 = 4
    pso_w: float = 1.2  # PSO baseline constants (the paper's: 1.2, 2, 2)
    pso_c1: float = 2.0
    pso_c2: float = 2.0
    spso_w: float = 0.7298  # Clerc & Kennedy (2002) constriction, as w, c1, c2
    spso_c: float = 1.49618
    init_spread: float = 0.5  # sigma: x = center * (1 + sigma * (2r - 1))
    # The box (see exojax.optim.search_space): "log", [bound_low, bound_high] x center searched in
    # log-gains, or "linear", [0, bound_scale x center] in the gains (the former box).
    space: str = "log"
    bound_low: float = 1 / 30
    bound_high: float = 30.0
    bound_scale: float = 4.0
    # |v| <= max_velocity * (upper - lower), per dimension, in search coordinates
    max_velocity: float = 0.2
    cmaes_sigma: float = 0.5  # CMA-ES's initial step size, in search coordinates per centre
    restarts: int = 1  # R independent starts in one batch, the best kept per group


def default_swarm_config() -> SwarmConfig:
    """The paper's setting: APSO, 30 particles, 150 iterations."""
    return SwarmConfig()


class SwarmState(NamedTuple):
    """What evolves during a run; a pytree for jit, vmap, scan and checkpointing. G counts the
    swarms of every start (R G with restarts); gains are in gain units, velocity in search
    coordinates (gains, or log-gains in the log box)."""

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
    c2 = c2_min + (c2_max - c2_min) * a and c1 = c_sum - c2. PSO and SPSO: constants.

    Args:
        config: the swarm settings.

    Returns:
        ``(w, c1, c2)``, each a jit-safe ``step -> value`` callable.

    Raises:
        ValueError: for a method that is not a swarm (CMA-ES has no such coefficients).
    """
    constants = {
        "pso": (config.pso_w, config.pso_c1, config.pso_c2),
        "spso": (config.spso_w, config.spso_c, config.spso_c),
    }
    if config.method in constants:
        return tuple(optax.constant_schedule(c) for c in constants[config.method])
    if config.method != "apso":
        raise ValueError(
            f"swarm method {config.method!r} has no coefficients; expected one of {SWARM_METHODS}"
        )
    # With K = 1 only k = 0 is used, where a = 0 for any positive span; a span of 0 would make
    # optax fall back to a constant and log about it.
    span = max(config.iterations - 1, 1)
    w = optax.linear_schedule(config.w_max, 0.0, span)
    c2 = optax.linear_schedule(config.c2_min, config.c2_max, span)
    return w, lambda k: config.c_sum - c2(k), c2


def init(key: jax.Array, center: jax.Array, config: SwarmConfig, tau_bounds: tuple | None = None):
    """Seeds G swarms around their centres (the Z-N gains), ``config.restarts`` times.

    Args:
        key: PRNG key.
        center: (G, D) centres; the box is `exojax.optim.search_space.bounds`'s.
        config: the swarm settings.
        tau_bounds: (lo, hi) s, the box of the filter's Tf where the centres are gain sets
            (K, 4) (`[control] tune_derivative_tau`); None: gains alone.

    Returns:
        A state at iteration 0 over R G swarms (start r's are rows r G .. r G + G - 1, drawn
        from `search_space.restart_keys`'s key r) with particle 0 of every swarm exactly at its
        centre, so the result is never worse than the centre, and every best still unset
        (+inf). For ``"cmaes"``, `exojax.optim.cmaes.init`'s state.

    Raises:
        ValueError: if ``config.particles``, ``config.iterations`` or ``config.restarts`` is
            below 1.
    """
    if config.particles < 1 or config.iterations < 1 or config.restarts < 1:
        raise ValueError("particles, iterations and restarts must be >= 1")
    if config.method == "cmaes":
        from exojax.optim import cmaes  # noqa: PLC0415  (evosax loads only where CMA-ES runs)

        return cmaes.init(key, center, config, tau_bounds)
    center = jnp.asarray(center, dtype=jnp.result_type(float))
    g, d = center.shape
    # A zero centre freezes its dim (lower == upper == 0).
    lower, upper = search_space.bounds(center, config, tau_bounds)
    r = search_space.by_restart(
        key,
        config.restarts,
        lambda k: jax.random.uniform(k, (g, config.particles, d), dtype=center.dtype),
    )
    center, lower, upper = (jnp.tile(a, (config.restarts, 1)) for a in (center, lower, upper))
    x = center[:, None] * (1.0 + config.init_spread * (2.0 * r - 1.0))
    x = jnp.clip(x, lower[:, None], upper[:, None]).at[:, 0].set(center)
    inf = jnp.full((config.restarts * g, config.particles), jnp.inf, dtype=center.dtype)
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
    key: jax.Array, state, fitness: jax.Array, config: SwarmConfig, tau_bounds: tuple | None = None
):
    """Records the fitness of ``state.position`` and moves every particle once.

    Args:
        key: PRNG key.
        state: the current state.
        fitness: (G, P) fitness (lower is better) of ``state.position``; NaN and +-inf mean a
            failed rollout and are treated as +inf.
        config: the swarm settings (static under jit).
        tau_bounds: as `init`'s (CMA-ES's search coordinates read it; the swarms' box is in
            the state).

    Returns:
        The state at iteration ``state.iteration + 1``. A run of K iterations scores K sets of
        positions and calls ``update`` K times (k = 0 .. K-1, so w reaches 0 on the last).
        Start r's draws come from `search_space.restart_keys(key, R)[r]`.
    """
    if config.method == "cmaes":
        from exojax.optim import cmaes  # noqa: PLC0415

        return cmaes.update(key, state, fitness, config, tau_bounds)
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
    shape = (state.position.shape[0] // config.restarts, *state.position.shape[1:])

    def draws(k):  # (G, 2, P, D): r1 and r2 of one start
        key_r1, key_r2 = jax.random.split(k)
        return jnp.stack(
            [jax.random.uniform(kr, shape, dtype=state.position.dtype) for kr in (key_r1, key_r2)],
            axis=1,
        )

    r = search_space.by_restart(key, config.restarts, draws)
    r1, r2 = r[:, 0], r[:, 1]
    # Everything moves in search coordinates (log-gains in the log box), the box's too.
    lower, upper = state.lower[:, None], state.upper[:, None]
    lo, hi = search_space.search_bounds(lower, upper, config.space)

    def coordinates(gains):
        return search_space.encode(gains, lower, upper, config.space)

    x = coordinates(state.position)
    v = (
        w * state.velocity
        + c1 * r1 * (coordinates(best_position) - x)
        + c2 * r2 * (coordinates(global_position[:, None]) - x)
    )
    v_max = config.max_velocity * (hi - lo)
    v = jnp.clip(v, -v_max, v_max)

    # Reflection keeps the particle's momentum inside the box.
    x, reflected = search_space.reflect(x + v, lo, hi)
    v = jnp.where(reflected, -v, v)

    return state._replace(
        position=search_space.decode(x, lower, upper, config.space),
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


def to_gains(
    position: jax.Array,
    mode: str,
    context: jax.Array | None = None,
    restarts: int = 1,
    columns: int = 3,
) -> jax.Array:
    """Maps swarm positions to one gain set per rollout.

    K gain groups (3 joint kinds, or 6 joints when the sides are tuned apart) and G swarms:
    G = K for ``"per_joint"`` and ``"cooperative"``, G = 1 over all 3 K gains for ``"joint"``.

    Args:
        position: (K, P, 3) for ``"per_joint"`` and ``"cooperative"``, (1, P, 3 K) for
            ``"joint"``; R times as many swarms with ``restarts`` R.
        mode: ``"per_joint"``, ``"joint"`` or ``"cooperative"``.
        context: (K, 3), the swarms' global bests; used by ``"cooperative"`` only.
        restarts: R, the independent starts laid out start-major along the swarm axis.
        columns: C, 3 (Kp, Ki, Kd) or 4 (with the filter's Tf): the joint mode's 3 K is C K.

    Returns:
        (P, K, 3) gains, group x (Kp, Ki, Kd). In per-joint mode particle p of every swarm
        shares rollout p: ``gains[p, j] = position[j, p]``. In cooperative mode (K P, K, 3):
        rollout ``j * P + p`` runs the other groups at their global bests and group j at particle
        p (van den Bergh & Engelbrecht 2004, CPSO-S), so every swarm is scored with the gains its
        best will finally be used with. With R starts, R times the rollouts, start-major: start
        r's rollouts are its own swarms' alone.
    """
    _check_mode(mode)
    if restarts > 1:
        starts = _by_start(position, restarts)
        context = None if context is None else _by_start(context, restarts)
        gains = jax.vmap(lambda p, c: to_gains(p, mode, c, columns=columns))(starts, context)
        return gains.reshape(-1, *gains.shape[2:])
    if mode == "per_joint":
        return jnp.swapaxes(position, 0, 1)
    if mode == "joint":
        return position[0].reshape(position.shape[1], -1, columns)
    swarms, particles = position.shape[:2]
    own = jnp.eye(swarms, dtype=bool)[:, None, :, None]  # (G, 1, group, 1): group j is swarm j's
    gains = jnp.where(own, position[:, :, None, :], context[None, None])
    return gains.reshape(swarms * particles, swarms, position.shape[2])


def _by_start(a: jax.Array, restarts: int) -> jax.Array:
    """(R G, ...) to (R, G, ...)."""
    return a.reshape(restarts, -1, *a.shape[1:])


def to_fitness(itae: jax.Array, mode: str, restarts: int = 1) -> jax.Array:
    """Maps the ITAE per group of each rollout to swarm fitness.

    Args:
        itae: (P, K) ITAE per rollout and group (joint kind or joint); (K P, K) when
            cooperative; R times the rows with ``restarts`` R, as `to_gains` lays them out.
        mode: ``"per_joint"`` and ``"cooperative"`` (each swarm scored by its own group) or
            ``"joint"`` (the sum).
        restarts: R.

    Returns:
        (K, P) or (1, P) fitness; (R K, P) or (R, P) with R starts.
    """
    _check_mode(mode)
    if restarts > 1:
        fitness = jax.vmap(lambda i: to_fitness(i, mode))(_by_start(itae, restarts))
        return fitness.reshape(-1, fitness.shape[-1])
    if mode == "per_joint":
        return jnp.swapaxes(itae, 0, 1)
    if mode == "joint":
        return jnp.sum(itae, axis=-1)[None]
    groups = itae.shape[-1]
    own = jnp.arange(groups)
    return itae.reshape(groups, -1, groups)[own, :, own]


def best_set(
    global_position: jax.Array,
    mode: str,
    global_fitness: jax.Array | None = None,
    restarts: int = 1,
    columns: int = 3,
) -> jax.Array:
    """The swarms' global bests, (K, C) or (1, C K), as one gain set (K, C), C = 3 or 4.

    With R starts (R K or R swarms), each swarm's best is taken from the start whose global
    fitness for it is lowest (the first on a tie), so ``global_fitness`` (R G,) is needed.
    """
    _check_mode(mode)
    if restarts > 1:
        positions = _by_start(global_position, restarts)  # (R, G, D)
        winner = jnp.argmin(_by_start(global_fitness, restarts), axis=0)  # (G,)
        global_position = positions[winner, jnp.arange(positions.shape[1])]
    return global_position.reshape(-1, columns)


def best_fitness_per_group(global_fitness: jax.Array, restarts: int = 1) -> jax.Array:
    """(..., R G) global fitness to (..., G): every swarm's best over the starts (leading axes:
    the runs of a group, read at once)."""
    shape = jnp.shape(global_fitness)
    return jnp.min(jnp.reshape(global_fitness, (*shape[:-1], restarts, -1)), axis=-2)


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
