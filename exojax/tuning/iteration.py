"""One tuning iteration on either engine: every particle's rollout and the swarms' bests rolled
out together, then the swarm update; and the scores of whole gain sets (the final candidates).

On `mjx` the rollout and the update are one jitted call; on `mujoco` the C engine scores the
particles and the jitted update runs on the host.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from exojax import config as cfg
from exojax.body.task import Task
from exojax.control import margin_floor
from exojax.core import gainset
from exojax.core import loop as control_loop
from exojax.engines.choice import rollouts_per_iteration
from exojax.engines.mujoco import rollout as rollout_mujoco
from exojax.optim import swarm


def make_iteration(
    task: Task, config: cfg.Config, backend: str, floor: margin_floor.MarginFloor | None = None
) -> tuple[Callable, Callable]:
    """`(iteration(state, key, k) -> (state, key, itae), score(state, gain sets (n, K, 3)))`.

    `score` returns (n, K).
    With a margin `floor` each rollout's fitness is its ITAE times the floor's factor of its
    gains (`exojax.control.margin_floor`), computed on the host from the state before the
    rollout (it depends on the gains alone); the ITAE returned stays the rollouts' own.
    Every iteration also rolls out the swarms' current bests together (the last row of its
    ITAE): in per-joint mode those bests were each scored beside other swarms' particles, never
    beside each other, and this is the only score of the set that will be used. Iteration k
    (0-based) reads the loop's measurement noise of stream `control_loop.tuning_stream(k)`, so a
    resumed run sees the noise an uninterrupted one did; `score` reads the evaluation stream.
    """
    mode, swarm_config = config.run.mode, config.swarm
    restarts = swarm_config.restarts

    def noise_of(k):
        return task.noise(control_loop.tuning_stream(k))

    def penalty_of(state):
        # The floor's factor of every rollout's gains, the bests rolled out together last
        # (their factor unused by the update); None without a floor, which leaves the fitness
        # the ITAE itself.
        if floor is None:
            return None
        gains = swarm.to_gains(state.position, mode, state.global_position, restarts)
        rows = np.concatenate([np.asarray(gains, float), best_gains(state, config)[None]])
        return floor.factor(rows)

    key_score = jax.random.key(0)  # unused by the scores: the update's draws are discarded
    if backend == "mjx":
        from exojax.engines.mjx import rollout as rollout_mjx  # noqa: PLC0415  (MJX loads only where it runs)

        groups = gainset.groups_of(config.run.sides)
        batch = rollouts_per_iteration(mode, swarm_config.particles, groups, restarts)
        device = rollout_mjx.put(task, config.run.mjx_impl, batch)
        rollout = jax.vmap(rollout_mjx.make_rollout(task), in_axes=(None, 0))

        @jax.jit
        def fused(device, state, key, penalty):
            key, key_update = jax.random.split(key)
            gains = swarm.to_gains(state.position, mode, state.global_position, restarts)
            combined = bests(state, config)
            itae = rollout(device, jnp.concatenate([gains, combined[None]]))
            weighted = itae if penalty is None else itae * penalty
            fitness = swarm.to_fitness(weighted[:-1], mode, restarts)
            return swarm.update(key_update, state, fitness, swarm_config), key, itae

        # Arrays made on the host are uncommitted, the iteration's outputs committed to the
        # device, and jit compiles once for each: committing every input up front keeps the
        # whole run to one compiled program.
        target = jax.devices()[0]

        device = jax.device_put(device, target)

        def iteration(state, key, k=None):
            # k None: the evaluation stream, the device's own table.
            noisy = device
            if k is not None:
                noisy = rollout_mjx.with_noise(device, jax.device_put(noise_of(k), target))
            penalty = penalty_of(state)
            if penalty is not None:
                penalty = jnp.asarray(penalty, jnp.float32)
            return fused(noisy, *jax.device_put((state, key, penalty), target))

        def score(state, gain_sets):
            # Each set runs through the compiled iteration as a swarm whose every rollout is that
            # set (same shapes, so no second program is built); the update's draws are unused.
            out = []
            for gains in gain_sets:
                position, center = swarm.uniform_position(
                    jnp.asarray(gains, jnp.float32), mode, swarm_config.particles, restarts
                )
                state = state._replace(position=position, global_position=center)
                out.append(np.asarray(iteration(state, key_score)[2][0]))
            return np.stack(out)

        return iteration, score

    update = jax.jit(functools.partial(swarm.update, config=swarm_config))

    def host(state, key, k):
        key, key_update = jax.random.split(key)
        gains = swarm.to_gains(state.position, mode, state.global_position, restarts)
        combined = bests(state, config)
        gains = np.asarray(jnp.concatenate([gains, combined[None]]), float)
        itae = rollout_mujoco.evaluate(task, gains, noise=noise_of(k))
        penalty = penalty_of(state)
        weighted = itae if penalty is None else itae * penalty
        fitness = swarm.to_fitness(jnp.asarray(weighted[:-1], jnp.float32), mode, restarts)
        return update(key_update, state, fitness), key, itae

    return host, lambda state, gains: rollout_mujoco.evaluate(task, np.asarray(gains, float))


def bests(state, config: cfg.Config) -> jax.Array:
    """The global best of every swarm as one gain set (K, 3); with restarts, every group's from
    the start that scored it lowest."""
    return swarm.best_set(
        state.global_position, config.run.mode, state.global_fitness, config.swarm.restarts
    )


def best_gains(state, config: cfg.Config) -> np.ndarray:
    """`bests` on the host, as float64."""
    return np.asarray(bests(state, config), dtype=float)
