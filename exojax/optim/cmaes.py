"""CMA-ES over PID gains (evosax's), as pure ``(init, update)`` over G independent strategies.

CMA-ES is Hansen & Ostermeier (2001), "Completely derandomized self-adaptation in evolution
strategies", Evolutionary Computation 9(2); the implementation is evosax 0.3.2's ``CMA_ES``
(Lange 2023, "evosax: JAX-based evolution strategies"), one strategy per swarm, vmapped over
the swarm axis. It minimises and knows no bounds, so it searches the coordinates of
`exojax.optim.search_space` (log-gains by default, normalised by the centre so that one step size
fits Kp, Ki and Kd alike) and every asked point is reflected into the box; the reflected point
is what is scored and told. The state's leading fields are `exojax.optim.swarm.SwarmState`'s,
so that the tuning driver reads a population, its bests and the box the same way for every method.
"""

import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from exojax.optim import search_space


class CMAState(NamedTuple):
    """What evolves; a pytree for jit, vmap and checkpointing. G counts every start's swarms."""

    position: jax.Array  # (G, P, D) the population asked, in gains, inside the box
    global_position: jax.Array  # (G, D) best gains scored yet
    global_fitness: jax.Array  # (G,)
    lower: jax.Array  # (G, D) fixed for the run
    upper: jax.Array  # (G, D) fixed for the run
    iteration: jax.Array  # () int32
    center: jax.Array  # (G, D) fixed: the unit of the search coordinates
    strategy: Any  # evosax's CMA-ES state, every leaf with a leading G axis


def require_evosax() -> None:
    """Raises ImportError with the install line when evosax is missing."""
    try:
        import evosax  # noqa: F401, PLC0415
    except ImportError:
        raise ImportError("CMA-ES needs evosax: pip install evosax==0.3.2") from None


@functools.cache
def _strategy(population: int, dims: int):
    """One CMA-ES object per shape: evosax's jitted methods take it as a static argument, so
    the same object keeps their compiled programs."""
    from evosax.algorithms import CMA_ES  # noqa: PLC0415

    return CMA_ES(population_size=population, solution=jnp.zeros(dims))


def _params(es, config):
    return es.default_params.replace(std_init=jnp.asarray(config.cmaes_sigma))


def _unit(gains, center, lower, upper, space):
    """Gains to search coordinates per centre: log(x / c) in the log box, x / c in the linear."""
    ratio = jnp.where(center != 0, gains / jnp.where(center != 0, center, 1.0), 0.0)
    return search_space.encode(ratio, lower, upper, space)


def _gains(u, center, unit_lower, unit_upper, space, lower, upper):
    """Search coordinates per centre back to gains inside [lower, upper] (0 where the centre
    is 0: frozen); the clip takes back the product's rounding past a bound."""
    return jnp.clip(center * search_space.decode(u, unit_lower, unit_upper, space), lower, upper)


def _unit_box(center, config, tau_bounds=None):
    # The box of the ratios x / c, the same for every gain: [low, high] or [0, bound_scale]; a
    # filter Tf's is its own box over its centre.
    lower, upper = search_space.bounds(jnp.where(center != 0, 1.0, 0.0), config)
    if tau_bounds is None:
        return lower, upper
    tau = search_space.tau_columns(center.shape[-1])
    safe = jnp.where(tau, center, 1.0)
    return jnp.where(tau, tau_bounds[0] / safe, lower), jnp.where(tau, tau_bounds[1] / safe, upper)


def _keys(key, restarts: int, swarms: int):
    """Two keys per swarm (G,) each, drawn start by start: start r's come from
    `search_space.restart_keys(key, R)[r]` alone, as a single start's from its key."""

    def draw(k):  # (swarms of one start, 2)
        return jnp.stack(
            [jax.random.split(kk, swarms // restarts) for kk in jax.random.split(k)], 1
        )

    keys = search_space.by_restart(key, restarts, draw)
    return keys[:, 0], keys[:, 1]


def _ask(keys, strategy, es, params, box):
    """A population per swarm (G, P, D), reflected into the box (search coordinates)."""
    population, strategy = jax.vmap(es.ask, in_axes=(0, 0, None))(keys, strategy, params)
    return search_space.reflect(population, *box)[0], strategy


def init(key: jax.Array, center: jax.Array, config, tau_bounds=None) -> CMAState:
    """G strategies with their mean at the centres, ``config.restarts`` times.

    Args:
        key: PRNG key.
        center: (G, D) centres (the Z-N gains).
        config: the swarm settings (``particles`` is the population, ``cmaes_sigma`` the initial
            step size in search coordinates).
        tau_bounds: the filter Tf's box where the centres carry Tf (`search_space.bounds`).

    Returns:
        A state at iteration 0 whose first population has particle 0 of every swarm at its
        centre, and no best yet (+inf).

    Raises:
        ImportError: evosax is missing.
    """
    require_evosax()
    center = jnp.tile(jnp.asarray(center, jnp.result_type(float)), (config.restarts, 1))
    swarms, dims = center.shape
    lower, upper = search_space.bounds(center, config, tau_bounds)
    unit_lower, unit_upper = _unit_box(center, config, tau_bounds)
    box = search_space.search_bounds(unit_lower[:, None], unit_upper[:, None], config.space)
    es = _strategy(config.particles, dims)
    params = _params(es, config)
    # The init keys are unused by CMA-ES's init, but its API takes them.
    keys_init, keys_ask = _keys(key, config.restarts, swarms)
    mean = _unit(center, center, unit_lower, unit_upper, config.space)
    strategy = jax.vmap(es.init, in_axes=(0, 0, None))(keys_init, mean, params)
    population, strategy = _ask(keys_ask, strategy, es, params, box)
    population = population.at[:, 0].set(mean)
    position = _gains(
        population,
        center[:, None],
        unit_lower[:, None],
        unit_upper[:, None],
        config.space,
        lower[:, None],
        upper[:, None],
    )
    return CMAState(
        position=position,
        global_position=center,
        global_fitness=jnp.full((swarms,), jnp.inf, center.dtype),
        lower=lower,
        upper=upper,
        iteration=jnp.zeros((), jnp.int32),
        center=center,
        strategy=strategy,
    )


def update(
    key: jax.Array, state: CMAState, fitness: jax.Array, config, tau_bounds=None
) -> CMAState:
    """Tells every strategy the fitness of its population and asks the next one.

    Args:
        key: PRNG key.
        state: the current state.
        fitness: (G, P) fitness (lower is better) of ``state.position``; NaN and +-inf are +inf.
        config: the swarm settings (static under jit).
        tau_bounds: as `init`'s.

    Returns:
        The state at iteration ``state.iteration + 1``; start r's draws come from
        `search_space.restart_keys(key, R)[r]`.
    """
    fitness = jnp.asarray(fitness, state.global_fitness.dtype)
    fitness = jnp.where(jnp.isfinite(fitness), fitness, jnp.inf)
    winner = jnp.argmin(fitness, axis=1)
    swarms = jnp.arange(fitness.shape[0])
    candidate = fitness[swarms, winner]
    take = candidate < state.global_fitness  # strictly: a tie keeps the incumbent
    global_fitness = jnp.where(take, candidate, state.global_fitness)
    global_position = jnp.where(
        take[:, None], state.position[swarms, winner], state.global_position
    )

    es = _strategy(*state.position.shape[1:])
    params = _params(es, config)
    center = state.center[:, None]
    unit_lower, unit_upper = _unit_box(state.center, config, tau_bounds)
    unit_lower, unit_upper = unit_lower[:, None], unit_upper[:, None]
    box = search_space.search_bounds(unit_lower, unit_upper, config.space)
    told = _unit(state.position, center, unit_lower, unit_upper, config.space)
    keys_tell, keys_ask = _keys(key, config.restarts, len(swarms))
    strategy, _ = jax.vmap(es.tell, in_axes=(0, 0, 0, 0, None))(
        keys_tell, told, fitness, state.strategy, params
    )
    population, strategy = _ask(keys_ask, strategy, es, params, box)
    return state._replace(
        position=_gains(
            population,
            center,
            unit_lower,
            unit_upper,
            config.space,
            state.lower[:, None],
            state.upper[:, None],
        ),
        global_position=global_position,
        global_fitness=global_fitness,
        iteration=state.iteration + 1,
        strategy=strategy,
    )
