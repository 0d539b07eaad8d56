"""Tests of exojax.swarm: invariants of the pure PSO/APSO/SPSO/CMA-ES core, on a CPU."""

import dataclasses
import functools
import logging

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from exojax.optim import search_space, swarm

# Compiling is most of the cost on a small CPU, so the tests share one jitted init and update
# and, where they can, one shape (G, P, D) = (6, 8, 3) and one config.
INIT = jax.jit(swarm.init, static_argnames="config")
STEP = jax.jit(swarm.update, static_argnames="config")
SMALL = dataclasses.replace(swarm.default_swarm_config(), particles=8, iterations=40)
LINEAR = dataclasses.replace(SMALL, space="linear")  # the former box, [0, 4 x centre]
# Six swarms, among them zero components (frozen dims) and widely different scales.
CENTER = jnp.array(
    [
        [1.0, 2.0, 0.5],
        [3.0, 0.0, 1.0],
        [0.2, 0.2, 0.2],
        [5.0, 1.0, 9.0],
        [100.0, 0.01, 0.0],
        [1.0, 1.0, 1.0],
    ]
)
G, P = CENTER.shape[0], SMALL.particles


@functools.partial(jax.jit, static_argnums=1)
def _random_fitness(key, shape):
    """Uniform fitness with about a fifth of the entries NaN, +inf or -inf."""
    key_f, key_bad, key_kind = jax.random.split(key, 3)
    f = jax.random.uniform(key_f, shape, minval=0.0, maxval=10.0)
    bad = jax.random.uniform(key_bad, shape) < 0.2
    kind = jax.random.randint(key_kind, shape, 0, 3)
    junk = jnp.array([jnp.nan, jnp.inf, -jnp.inf])[kind]
    return jnp.where(bad, junk, f)


def _run_random(config, steps, seed=0):
    """Yields (before, after) states over `steps` updates with random fitness."""
    key = jax.random.key(seed)
    key, key_init = jax.random.split(key)
    state = INIT(key_init, CENTER, config=SMALL)
    for _ in range(steps):
        key, key_f, key_u = jax.random.split(key, 3)
        new = STEP(key_u, state, _random_fitness(key_f, (G, P)), config=config)
        yield state, new
        state = new


def _assert_in_bounds(state):
    assert np.all(state.position >= state.lower[:, None])
    assert np.all(state.position <= state.upper[:, None])


@pytest.mark.parametrize("method", ["apso", "pso", "spso"])
def test_bests_never_worsen(method):
    """Personal and global bests never get worse, and the global best is the best personal."""
    config = dataclasses.replace(SMALL, method=method)
    for old, new in _run_random(config, 40):
        assert np.all(new.best_fitness <= old.best_fitness)
        assert np.all(new.global_fitness <= old.global_fitness)
        np.testing.assert_array_equal(new.global_fitness, new.best_fitness.min(axis=1))
        assert not np.any(np.isnan(new.best_fitness))
        assert np.all(new.best_fitness > -np.inf)


@pytest.mark.parametrize("space", ["log", "linear"])
@pytest.mark.parametrize("method", ["apso", "pso", "spso"])
def test_positions_stay_in_bounds(method, space):
    """Positions stay inside [lower, upper] after every update, and a zero centre stays frozen,
    in the log box and the linear one."""
    config = dataclasses.replace(SMALL, method=method, space=space)
    for _, new in _run_random(config, 40, seed=3):
        _assert_in_bounds(new)
        assert np.all(np.isfinite(new.velocity))
    np.testing.assert_array_equal(new.position[1, :, 1], 0.0)
    np.testing.assert_array_equal(new.position[4, :, 2], 0.0)


def test_nan_never_wins():
    """NaN and +-inf fitness never become a best; one finite value among them does."""
    state = INIT(jax.random.key(0), CENTER, config=SMALL)
    bad = jnp.tile(jnp.array([jnp.nan, jnp.inf, -jnp.inf, jnp.nan]), (G, 2))
    new = STEP(jax.random.key(1), state, bad.at[1, 5].set(3.0), config=SMALL)
    for g in (0, 2, 3, 4, 5):
        assert new.global_fitness[g] == np.inf
        assert np.all(new.best_fitness[g] == np.inf)
        np.testing.assert_array_equal(new.global_position[g], CENTER[g])
    assert new.global_fitness[1] == 3.0
    np.testing.assert_array_equal(new.global_position[1], state.position[1, 5])
    # Later junk does not displace it.
    newer = STEP(jax.random.key(2), new, jnp.full((G, P), -jnp.inf), config=SMALL)
    assert newer.global_fitness[1] == 3.0
    np.testing.assert_array_equal(newer.global_position[1], state.position[1, 5])


def test_global_best_needs_strictly_lower():
    """A tie with the global best keeps the incumbent position."""
    state = INIT(jax.random.key(0), CENTER, config=SMALL)
    first = STEP(jax.random.key(1), state, jnp.full((G, P), 2.0).at[:, 3].set(1.0), config=SMALL)
    tie = jnp.full((G, P), 5.0).at[:, 6].set(1.0)
    second = STEP(jax.random.key(2), first, tie, config=SMALL)
    np.testing.assert_array_equal(second.global_position, first.global_position)
    np.testing.assert_array_equal(second.global_position, state.position[:, 3])


def test_positions_stay_in_bounds_with_huge_velocities():
    """Steps many times the box width still end inside it."""
    config = dataclasses.replace(SMALL, max_velocity=100.0)
    state = INIT(jax.random.key(0), CENTER, config=SMALL)
    for sign in (1.0, -1.0):
        huge = state._replace(velocity=jnp.full_like(state.velocity, sign * 1e6))
        _assert_in_bounds(STEP(jax.random.key(1), huge, jnp.zeros((G, P)), config=config))


def test_reflection_flips_velocity():
    """A component reflected off a bound comes back inside with its velocity reversed."""
    config = dataclasses.replace(LINEAR, method="pso", pso_w=1.0, pso_c1=0.0, pso_c2=0.0)
    state = INIT(jax.random.key(0), jnp.ones((G, 3)), config=LINEAR)
    state = state._replace(
        position=jnp.full_like(state.position, 3.9), velocity=jnp.full_like(state.velocity, 2.0)
    )
    new = STEP(jax.random.key(1), state, jnp.zeros((G, P)), config=config)
    # v is clamped to 0.2 * 4 = 0.8, so 3.9 + 0.8 = 4.7 reflects off 4 to 3.3.
    np.testing.assert_allclose(new.position, 3.3, rtol=1e-6)
    np.testing.assert_allclose(new.velocity, -0.8, rtol=1e-6)


def test_jit_equals_eager():
    """The jitted update gives the eager update's result for the same key."""
    state = INIT(jax.random.key(0), CENTER, config=SMALL)
    key = jax.random.key(7)
    for _ in range(3):
        key, key_f, key_u = jax.random.split(key, 3)
        fitness = _random_fitness(key_f, (G, P))
        eager = swarm.update(key_u, state, fitness, SMALL)
        jitted = STEP(key_u, state, fitness, config=SMALL)
        for a, b in zip(eager, jitted, strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-6)
        state = eager


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_apso_converges_on_shifted_sphere(seed):
    """APSO at the paper's size finds the minimum of a shifted sphere inside the bounds."""
    config = swarm.default_swarm_config()
    optimum = jnp.array([1.7, 0.6, 2.3])
    key = jax.random.key(seed)
    key, key_init = jax.random.split(key)
    state = INIT(key_init, jnp.ones((2, 3)), config=config)
    for _ in range(config.iterations):
        key, key_u = jax.random.split(key)
        state = STEP(key_u, state, jnp.sum((state.position - optimum) ** 2, -1), config=config)
    assert int(state.iteration) == config.iterations
    assert np.all(state.global_fitness < 1e-6)
    np.testing.assert_allclose(state.global_position, jnp.tile(optimum, (2, 1)), atol=1e-3)


def test_apso_schedules_match_design():
    """APSO: w falls 1.2 -> 0, c2 rises 1 -> 2 and c1 = 4 - c2 >= c2 at every iteration."""
    config = dataclasses.replace(swarm.default_swarm_config(), iterations=151)
    w, c1, c2 = swarm.schedules(config)
    for k, expected in [(0, (1.2, 3.0, 1.0)), (75, (0.6, 2.5, 1.5)), (150, (0.0, 2.0, 2.0))]:
        np.testing.assert_allclose([w(k), c1(k), c2(k)], expected, rtol=1e-6, atol=1e-6)
    ks = jnp.arange(151)
    assert np.all(c1(ks) >= c2(ks))
    np.testing.assert_allclose(c1(ks) + c2(ks), 4.0, rtol=1e-6)
    assert np.all(np.diff(w(ks)) < 0) and np.all(np.diff(c2(ks)) > 0)
    # Traced int steps, as inside a jitted update.
    np.testing.assert_allclose(jax.jit(w)(jnp.int32(75)), 0.6, rtol=1e-6)

    w, c1, c2 = swarm.schedules(swarm.default_swarm_config())  # K = 150, K - 1 odd
    np.testing.assert_allclose([w(0), c1(0), c2(0)], [1.2, 3.0, 1.0], rtol=1e-6)
    np.testing.assert_allclose([w(149), c1(149), c2(149)], [0.0, 2.0, 2.0], atol=1e-6)


def test_pso_schedules_are_constant():
    """PSO uses the paper's constants w = 1.2, c1 = 2, c2 = 2 at every iteration."""
    w, c1, c2 = swarm.schedules(dataclasses.replace(SMALL, method="pso"))
    for k in (0, 20, 39, jnp.int32(5)):
        np.testing.assert_allclose([w(k), c1(k), c2(k)], [1.2, 2.0, 2.0])


def test_unknown_method_and_mode_raise():
    """Unknown methods and modes raise ValueError."""
    with pytest.raises(ValueError):
        swarm.schedules(dataclasses.replace(SMALL, method="ga"))
    for fn in (swarm.to_gains, swarm.to_fitness, swarm.swarm_center):
        with pytest.raises(ValueError):
            fn(jnp.ones((3, 3)), "per_leg")


def test_init_particle_zero_and_spread():
    """Particle 0 is exactly the centre; the rest lie in centre * [1 - s, 1 + s] within bounds."""
    state = INIT(jax.random.key(0), CENTER, config=LINEAR)
    s = SMALL.init_spread
    assert state.position.shape == (G, P, 3)
    np.testing.assert_array_equal(state.position[:, 0], CENTER)
    assert np.all(state.position >= (CENTER * (1 - s))[:, None] * (1 - 1e-6))
    assert np.all(state.position <= (CENTER * (1 + s))[:, None] * (1 + 1e-6))
    _assert_in_bounds(state)
    np.testing.assert_array_equal(state.lower, 0.0)
    np.testing.assert_allclose(state.upper, LINEAR.bound_scale * CENTER)
    # The log box: [centre / 30, 30 x centre], the same draws inside it.
    log = INIT(jax.random.key(0), CENTER, config=SMALL)
    np.testing.assert_allclose(log.lower, CENTER / 30, rtol=1e-6)
    np.testing.assert_allclose(log.upper, 30 * CENTER, rtol=1e-6)
    np.testing.assert_array_equal(log.position, state.position)
    np.testing.assert_array_equal(state.velocity, 0.0)
    np.testing.assert_array_equal(state.best_position, state.position)
    assert np.all(state.best_fitness == np.inf) and np.all(state.global_fitness == np.inf)
    np.testing.assert_array_equal(state.global_position, CENTER)
    assert state.iteration.dtype == jnp.int32 and int(state.iteration) == 0


def test_many_swarms_in_one_call():
    """G is a plain batch axis: every swarm takes its global best from its own fitness."""
    state = INIT(jax.random.key(0), CENTER, config=SMALL)
    fitness = jnp.arange(G * P, 0.0, -1.0).reshape(G, P)  # best is each swarm's last particle
    new = STEP(jax.random.key(1), state, fitness, config=SMALL)
    assert new.position.shape == (G, P, 3) and new.global_fitness.shape == (G,)
    np.testing.assert_array_equal(new.global_fitness, fitness[:, -1])
    np.testing.assert_array_equal(new.global_position, state.position[:, -1])


def test_to_gains_and_to_fitness():
    """Particle p of swarm j is gains[p, j]; each swarm is scored by its own joint's ITAE."""
    p = 5
    position = jnp.arange(3 * p * 3, dtype=float).reshape(3, p, 3)
    gains = swarm.to_gains(position, "per_joint")
    assert gains.shape == (p, 3, 3)
    for j in range(3):
        for i in range(p):
            np.testing.assert_array_equal(gains[i, j], position[j, i])
    joint = swarm.to_gains(position.transpose(1, 0, 2).reshape(1, p, 9), "joint")
    np.testing.assert_array_equal(joint, gains)

    itae = jnp.arange(p * 3, dtype=float).reshape(p, 3)
    per_joint = swarm.to_fitness(itae, "per_joint")
    assert per_joint.shape == (3, p)
    np.testing.assert_array_equal(per_joint[2, 4], itae[4, 2])
    np.testing.assert_array_equal(swarm.to_fitness(itae, "joint"), itae.sum(-1)[None])

    zn = jnp.arange(9.0).reshape(3, 3)
    np.testing.assert_array_equal(swarm.swarm_center(zn, "per_joint"), zn)
    center = swarm.swarm_center(zn, "joint")
    assert center.shape == (1, 9)
    # A joint-mode centre (particle 0 after init) maps back to the Z-N gains.
    np.testing.assert_array_equal(swarm.to_gains(center[:, None], "joint")[0], zn)


def test_single_iteration(caplog):
    """K = 1 builds its schedules without a division by zero or an optax fallback."""
    config = dataclasses.replace(SMALL, iterations=1)
    with caplog.at_level(logging.INFO):
        w, c1, c2 = swarm.schedules(config)
    assert not caplog.records
    np.testing.assert_allclose([w(0), c1(0), c2(0)], [1.2, 3.0, 1.0], rtol=1e-6)
    state = INIT(jax.random.key(0), CENTER, config=SMALL)
    new = STEP(jax.random.key(1), state, jnp.ones((G, P)), config=config)
    assert int(new.iteration) == 1 and np.all(np.isfinite(new.position))


def test_cooperative_rollouts_put_each_particle_in_the_bests_context():
    """Cooperative rollout j*P+p runs joint j at particle p and the other joints at their bests."""
    position = jax.random.uniform(jax.random.key(3), (3, 4, 3))
    context = jnp.arange(9.0).reshape(3, 3) + 100.0
    gains = swarm.to_gains(position, "cooperative", context)
    assert gains.shape == (12, 3, 3)
    for j in range(3):
        for p in range(4):
            expected = context.at[j].set(position[j, p])
            np.testing.assert_array_equal(gains[j * 4 + p], expected)
    itae = jnp.arange(36.0).reshape(12, 3)
    fitness = swarm.to_fitness(itae, "cooperative")
    assert fitness.shape == (3, 4)
    for j in range(3):
        np.testing.assert_array_equal(fitness[j], itae[j * 4 : (j + 1) * 4, j])


def test_six_swarms_per_joint_each_scored_by_its_own_joint():
    """With the sides apart, per-joint mode runs six swarms: particle p of swarm j is joint j of
    rollout p, and swarm j's fitness is joint j's ITAE."""
    p = 4
    position = jnp.arange(6 * p * 3, dtype=float).reshape(6, p, 3)
    gains = swarm.to_gains(position, "per_joint")
    assert gains.shape == (p, 6, 3)
    np.testing.assert_array_equal(gains[2, 4], position[4, 2])
    itae = jnp.arange(p * 6, dtype=float).reshape(p, 6)
    fitness = swarm.to_fitness(itae, "per_joint")
    assert fitness.shape == (6, p)
    np.testing.assert_array_equal(fitness[5, 1], itae[1, 5])


def test_joint_mode_over_eighteen_gains():
    """Joint mode with the sides apart is one swarm over 18 gains whose centre maps back to the
    six joints' set, scored by the sum over the six joints."""
    zn = jnp.arange(18.0).reshape(6, 3)
    center = swarm.swarm_center(zn, "joint")
    assert center.shape == (1, 18)
    np.testing.assert_array_equal(swarm.to_gains(center[:, None], "joint")[0], zn)
    np.testing.assert_array_equal(swarm.best_set(center, "joint"), zn)
    itae = jnp.ones((5, 6))
    np.testing.assert_array_equal(swarm.to_fitness(itae, "joint"), jnp.full((1, 5), 6.0))


def test_cooperative_with_six_swarms():
    """Cooperative rollout j*P+p runs joint j (of six) at particle p, the others at their bests."""
    position = jax.random.uniform(jax.random.key(4), (6, 2, 3))
    context = jnp.arange(18.0).reshape(6, 3) + 100.0
    gains = swarm.to_gains(position, "cooperative", context)
    assert gains.shape == (12, 6, 3)
    np.testing.assert_array_equal(gains[4 * 2 + 1], context.at[4].set(position[4, 1]))
    itae = jnp.arange(72.0).reshape(12, 6)
    fitness = swarm.to_fitness(itae, "cooperative")
    assert fitness.shape == (6, 2)
    np.testing.assert_array_equal(fitness[4], itae[8:10, 4])


def test_log_reflection_is_a_factor_and_flips_velocity():
    """In the log box a step past 30 x centre reflects off it by the same factor (in log-gains),
    and comes back inside with its velocity reversed."""
    config = dataclasses.replace(SMALL, method="pso", pso_w=1.0, pso_c1=0.0, pso_c2=0.0)
    state = INIT(jax.random.key(0), jnp.ones((G, 3)), config=config)
    # v_max = 0.2 * ln 900 = 1.3605; from ln 25 a step of 1.3605 lands past ln 30 and reflects.
    state = state._replace(
        position=jnp.full_like(state.position, 25.0), velocity=jnp.full_like(state.velocity, 9.0)
    )
    new = STEP(jax.random.key(1), state, jnp.zeros((G, P)), config=config)
    v_max = 0.2 * np.log(900.0)
    expected = np.exp(2 * np.log(30.0) - (np.log(25.0) + v_max))
    np.testing.assert_allclose(new.position, expected, rtol=1e-5)
    np.testing.assert_allclose(new.velocity, -v_max, rtol=1e-5)
    _assert_in_bounds(new)
    # Down past centre / 30 likewise, and no gain of the box ever reaches 0.
    low = state._replace(
        position=jnp.full_like(state.position, 0.04), velocity=jnp.full_like(state.velocity, -9.0)
    )
    new = STEP(jax.random.key(1), low, jnp.zeros((G, P)), config=config)
    np.testing.assert_allclose(new.position, np.exp(2 * np.log(1 / 30) - np.log(0.04) + v_max))
    _assert_in_bounds(new)
    assert np.all(new.position > 0)


def test_search_space_round_trips_and_freezes_zero_centres():
    """encode/decode round-trip in both boxes; a zero centre's gain stays 0 in the log box."""
    center = jnp.array([[2.0, 0.0, 0.5]])
    for space in search_space.SPACES:
        config = dataclasses.replace(SMALL, space=space)
        lower, upper = search_space.bounds(center, config)
        x = jnp.array([[3.0, 0.0, 0.2]])
        u = search_space.encode(x, lower, upper, space)
        np.testing.assert_allclose(search_space.decode(u, lower, upper, space), x, rtol=1e-6)
    lower, upper = search_space.bounds(center, SMALL)
    np.testing.assert_array_equal([lower[0, 1], upper[0, 1]], 0.0)
    assert search_space.decode(jnp.array([[0.0, 5.0, 0.0]]), lower, upper, "log")[0, 1] == 0.0
    with pytest.raises(ValueError):
        search_space.bounds(center, dataclasses.replace(SMALL, space="cubic"))


def test_at_bound_flags_gains_within_two_percent():
    """at_bound flags a gain within 2 % of a bound (of the width for a bound of 0), not one
    3 % inside, and never a frozen gain."""
    lower = np.array([[1.0, 0.0, 0.0, 0.0]])
    upper = np.array([[30.0, 4.0, 0.0, 4.0]])
    gains = np.array([[1.019, 0.079, 0.0, 3.88]])
    low, high = search_space.at_bound(gains, lower, upper)
    np.testing.assert_array_equal(low, [[True, True, False, False]])
    np.testing.assert_array_equal(high, [[False, False, False, False]])
    low, high = search_space.at_bound(np.array([[1.031, 0.081, 0.0, 3.93]]), lower, upper)
    np.testing.assert_array_equal(low, [[False, False, False, False]])
    np.testing.assert_array_equal(high, [[False, False, False, True]])


@pytest.mark.parametrize("method", ["spso", "cmaes"])
def test_spso_and_cmaes_converge_on_shifted_sphere(method):
    """SPSO and CMA-ES find the minimum of a shifted sphere inside the log box."""
    config = dataclasses.replace(
        swarm.default_swarm_config(), method=method, particles=16, iterations=80
    )
    optimum = jnp.array([1.7, 0.6, 2.3])
    key = jax.random.key(0)
    key, key_init = jax.random.split(key)
    state = swarm.init(key_init, jnp.ones((2, 3)), config)
    for _ in range(config.iterations):
        key, key_u = jax.random.split(key)
        state = STEP(key_u, state, jnp.sum((state.position - optimum) ** 2, -1), config=config)
        _assert_in_bounds(state)
    assert int(state.iteration) == config.iterations
    assert np.all(state.global_fitness < 1e-5)
    np.testing.assert_allclose(state.global_position, jnp.tile(optimum, (2, 1)), atol=3e-3)


def test_spso_schedules_are_the_constriction_constants():
    """SPSO uses Clerc & Kennedy's w = 0.7298, c1 = c2 = 1.49618 at every iteration; CMA-ES has
    no such coefficients."""
    w, c1, c2 = swarm.schedules(dataclasses.replace(SMALL, method="spso"))
    for k in (0, 39, jnp.int32(5)):
        np.testing.assert_allclose([w(k), c1(k), c2(k)], [0.7298, 1.49618, 1.49618])
    with pytest.raises(ValueError):
        swarm.schedules(dataclasses.replace(SMALL, method="cmaes"))


def _single_starts(config, center, key, fitness_of, steps):
    """R runs of one start each, given the keys that start r of an R-start run draws from."""
    restarts = config.restarts
    one = dataclasses.replace(config, restarts=1)
    key, key_init = jax.random.split(key)
    states = [swarm.init(k, center, one) for k in search_space.restart_keys(key_init, restarts)]
    for _ in range(steps):
        key, key_u = jax.random.split(key)
        keys = search_space.restart_keys(key_u, restarts)
        states = [
            STEP(k, s, fitness_of(s.position, r), config=one)
            for r, (k, s) in enumerate(zip(keys, states, strict=True))
        ]
    return states


@pytest.mark.parametrize("method", ["apso", "cmaes"])
def test_restarts_equal_independent_single_starts(method):
    """R starts in one state are R single starts with the corresponding keys: every start's
    bests are the single run's, and best_set keeps, per group, the lowest of them."""
    config = dataclasses.replace(SMALL, method=method, restarts=3, iterations=6)
    center = jnp.array([[1.0, 2.0, 0.5], [3.0, 1.0, 1.0]])
    shifts = jnp.array([[1.7, 0.6, 2.3], [0.9, 1.1, 0.4], [2.5, 1.5, 0.7]])  # one per start

    def fitness_of(position, r):
        return jnp.sum((position - shifts[r]) ** 2, -1)

    key = jax.random.key(5)
    singles = _single_starts(config, center, key, fitness_of, config.iterations)
    key, key_init = jax.random.split(key)
    state = swarm.init(key_init, center, config)
    for _ in range(config.iterations):
        key, key_u = jax.random.split(key)
        starts = state.position.reshape(3, 2, *state.position.shape[1:])
        fitness = jnp.concatenate([fitness_of(starts[r], r) for r in range(3)])
        state = STEP(key_u, state, fitness, config=config)
    assert state.position.shape == (6, P, 3)
    for r, single in enumerate(singles):
        np.testing.assert_allclose(state.global_fitness[2 * r : 2 * r + 2], single.global_fitness)
        np.testing.assert_allclose(
            state.global_position[2 * r : 2 * r + 2], single.global_position, rtol=1e-6
        )
    by_start = np.stack([np.asarray(s.global_fitness) for s in singles])  # (R, G)
    winner = by_start.argmin(axis=0)
    expected = np.stack([singles[w].global_position[g] for g, w in enumerate(winner)])
    best = swarm.best_set(state.global_position, "per_joint", state.global_fitness, 3)
    np.testing.assert_allclose(best, expected, rtol=1e-6)
    np.testing.assert_allclose(
        swarm.best_fitness_per_group(state.global_fitness, 3), by_start.min(axis=0)
    )


def test_restarts_lay_rollouts_out_start_major():
    """With R starts, start r's rollouts are rows r n .. r n + n - 1 and each swarm is scored by
    its own start's rollouts, in per-joint and cooperative mode."""
    position = jax.random.uniform(jax.random.key(9), (2 * 3, 4, 3))
    context = jax.random.uniform(jax.random.key(10), (2 * 3, 3))
    for mode in ("per_joint", "cooperative"):
        gains = swarm.to_gains(position, mode, context, restarts=2)
        for r in range(2):
            own = swarm.to_gains(position[3 * r : 3 * r + 3], mode, context[3 * r : 3 * r + 3])
            n = own.shape[0]
            np.testing.assert_array_equal(gains[r * n : (r + 1) * n], own)
        itae = jax.random.uniform(jax.random.key(11), (gains.shape[0], 3))
        fitness = swarm.to_fitness(itae, mode, restarts=2)
        assert fitness.shape == (6, 4)
        np.testing.assert_array_equal(fitness[3:], swarm.to_fitness(itae[n:], mode))
