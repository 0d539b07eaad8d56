"""The tuning loop's jitted programs, each built once per group of runs and vmapped over its runs.

A group (`exojax.tuning.state.groups_of`) is runs of one swarm setting, mode and Tf box, whose
states are stacked leaf by leaf. Each iteration reads them through these programs: one call, and
one copy to the host, per group rather than per run (a 256-run cohort had been 256 traced
`jax.vmap`s and slices a program). The programs move and select values only (`swarm.to_gains`,
`swarm.best_set`, `swarm.to_fitness`'s permutations and its joint-mode sum over a set's groups,
the min over restarts), so each run's numbers are those it gets alone, to the bit:
tests/test_loop_programs.py compares them with the per-run forms on random inputs.

What stays on the host is the aggregate over a run's scenarios (`exojax.core.risk`): it is
float64 (a robust run's mean over 256 float32 scores), and JAX computes in float32 here.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import jax
import jax.numpy as jnp

from exojax.optim import swarm


def make_rows(config: swarm.SwarmConfig, mode: str, columns: int) -> Callable:
    """`rows(states) -> (rows (R, n, K, C), together (R, K, C))` of a group's stacked states:
    each run's rollouts of an iteration (its particles, then its swarms' bests as one set) and
    that set alone (`swarm.to_gains`, `swarm.best_set`)."""
    restarts = config.restarts

    def one(state):
        particles = swarm.to_gains(state.position, mode, state.global_position, restarts, columns)
        together = swarm.best_set(
            state.global_position, mode, state.global_fitness, restarts, columns
        )
        return jnp.concatenate([particles, together[None]]), together

    return jax.jit(jax.vmap(one))


def make_fitness(mode: str, restarts: int) -> Callable:
    """`fitness(itae (R, S, n, K) float32) -> (R, S, G, P)`: each run's fitness on each of its
    scenarios as its swarms read it (`swarm.to_fitness`), the last row (the bests rolled out
    together, which no swarm scores) dropped."""
    one = functools.partial(swarm.to_fitness, mode=mode, restarts=restarts)
    return jax.jit(jax.vmap(jax.vmap(lambda itae: one(itae[:-1]))))


def make_update(config: swarm.SwarmConfig, tau_bounds) -> Callable:
    """`update(keys (R,), states, fitness (R, G, P)) -> (states, keys)`: each run's key split
    before its own update, so who else is in the group never matters."""
    update = functools.partial(swarm.update, config=config, tau_bounds=tau_bounds)

    def one(key, state, fitness):
        key, key_update = jax.random.split(key)
        return update(key_update, state, fitness), key

    return jax.jit(jax.vmap(one))
