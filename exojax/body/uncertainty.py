"""What the model does not know, as ranges (`[uncertainty]`), and the worlds drawn from them.

A world is one draw of every uncertain quantity: the segments' masses and inertias (one relative
factor per segment group, both legs alike), the exoskeleton's link masses, the motors' lag,
the joints' damping and dry friction, the controller's delay (whole control periods added to
`[loop] delay_periods`), the encoder's noise, the feet's contact friction and softness (the
contact pairs' solref time constant), the support (the bars' stiffness, or the share of the
body's weight a harness carries), and a weaker side (one leg's motors' gear scaled below 1, so
the controller's command gives less torque than it asks for).

Two pure functions carry it, so that a tune and `certify` draw alike:
- `draw_worlds(u, seed, purpose, n)`: n `World`s. World i comes from its own generator seeded by
  (seed, purpose, i): the first n of a larger draw are the same n worlds, a resumed run draws
  what an uninterrupted one did, and a tune's worlds (`TUNING`) never meet certify's
  (`CERTIFY`) whatever the seeds. Every particle of a tune meets the same worlds, and they are
  drawn once for the whole run, not per iteration: the swarms keep each particle's best with
  the fitness it scored, so worlds redrawn each iteration would compare a best scored on one
  draw against a rival scored on another (the luckiest draw, not the best gains, would win);
  fixed worlds are common random numbers across particles and iterations alike (the usual
  variance-reduction device for comparing alternatives in simulation).
- `apply(task, world)`: the task on a copy of its model with the world's fields, its initial
  state at the world's own rest, and its loop's delay and noise; the nominal task is left as
  it is.

Ranges: a segment group's `*_mass` is a relative half-width f in [0, 1): its mass and inertia
are scaled by U(1 - f, 1 + f); the other ranges are [low, high] pairs, drawn uniformly (the
delay as a whole number of periods; `support_fraction` is a share of the weight, within [0, 1],
and its default [-1, -1] keeps the model's own). `draws = 0` turns it all off: nothing is drawn
and a run is today's, bit for bit.
"""

from __future__ import annotations

import copy
import dataclasses

import mujoco
import numpy as np

from exojax.body import addresses
from exojax.body.model import ModelError
from exojax.body.task import Task
from exojax.core import loop as control_loop
from exojax.core import risk

# Which world a generator draws: a tune's worlds and certify's are never the same ones.
TUNING = 0
CERTIFY = 1

# The built-in model's bodies of each group (`models/exo_human.xml`, `exojax.body.model`).
SEGMENTS = {
    "trunk": ("hat",),
    "thigh": ("thigh_l", "thigh_r"),
    "shank": ("shank_l", "shank_r"),
    "foot": ("foot_l", "foot_r"),
}
EXO_BODIES = ("waist", "exo_femur_l", "exo_tibia_l", "exo_foot_l")
EXO_BODIES += tuple(b.replace("_l", "_r") for b in EXO_BODIES[1:])
SUPPORT_JOINT = "trunk_z"  # the trunk's vertical slide: the bars' spring, or free under a harness
HARNESS_BODY = "hat"  # the harness's force: MuJoCo's gravity compensation on the trunk
NO_HARNESS = (
    f"uncertainty.support_fraction: the model has no harness (no free {SUPPORT_JOINT} with "
    f"gravity compensation on {HARNESS_BODY!r})"
)
LEGS = ("left", "right")


# `support_fraction`'s default: no range, each world's harness carries the model's own share.
MODEL_FRACTION = (-1.0, -1.0)


@dataclasses.dataclass(frozen=True)
class UncertaintyConfig:
    """`[uncertainty]`: how many worlds a tune scores each gain set on, how their scores become
    one, and the ranges each world is drawn from (every range's default draws the nominal)."""

    draws: int = 0  # worlds per gain set in a tune; 0: the exact model alone (today's run)
    aggregate: str = "mean"  # over the worlds: "mean", "max" or "cvar" (exojax.core.risk)
    alpha: float = 0.1  # CVaR's tail fraction
    # With a margin floor, how a set's floor factors on the worlds become the one it is held by:
    # "max", the worst world's (the default); "mean" or "cvar" (at alpha), which still tell sets
    # apart where some world's loop is unstable for all of them (docs/robust.md).
    floor_over: str = "max"
    seed: int = -1  # the worlds' seed; -1: the run's seed
    trunk_mass: float = 0.0  # relative half-width of the trunk's mass and inertia
    thigh_mass: float = 0.0
    shank_mass: float = 0.0
    foot_mass: float = 0.0
    exo_mass: float = 0.0  # the exoskeleton's links (one factor for all)
    motor_lag: tuple[float, float] = (1.0, 1.0)  # x the motors' time constant
    damping: tuple[float, float] = (1.0, 1.0)  # x the six joints' damping
    frictionloss: tuple[float, float] = (0.0, 0.0)  # N m, the six joints' dry friction
    delay_periods: tuple[int, int] = (0, 0)  # control periods added to [loop] delay_periods
    noise_std: tuple[float, float] = (0.0, 0.0)  # rad, the encoder's noise (replaces [loop]'s)
    contact_friction: tuple[float, float] = (1.0, 1.0)  # x the feet's sliding friction
    contact_timeconst: tuple[float, float] = (1.0, 1.0)  # x the contacts' solref time constant
    # x the bars' stiffness (the trunk's vertical spring; `[exo] support = "bars"` only).
    support_stiffness: tuple[float, float] = (1.0, 1.0)
    weak_side: float = 0.0  # one leg (drawn) has its motors' torque x U(1 - weak_side, 1)
    # The share of the world's weight the harness carries (`[exo] support = "harness"` only),
    # within [0, 1]; [-1, -1]: the model's own (`[exo] support_fraction`).
    support_fraction: tuple[float, float] = MODEL_FRACTION

    @property
    def on(self) -> bool:
        return self.draws > 0

    @property
    def varies_loop(self) -> bool:
        """Whether worlds differ in the loop (delay, noise): the C engine's native loop only."""
        return self.delay_periods != (0, 0) or self.noise_std != (0.0, 0.0)


def default_uncertainty_config() -> UncertaintyConfig:
    return UncertaintyConfig()


def nominal(u: UncertaintyConfig) -> bool:
    """Whether every range is the nominal one: each world is then the exact model."""
    keep = {k: getattr(u, k) for k in ("draws", "aggregate", "alpha", "floor_over", "seed")}
    return dataclasses.replace(UncertaintyConfig(), **keep) == u


MASS_KEYS = ("trunk_mass", "thigh_mass", "shank_mass", "foot_mass", "exo_mass")
SCALE_KEYS = (
    "motor_lag",
    "damping",
    "contact_friction",
    "contact_timeconst",
    "support_stiffness",
)


def checks(u: UncertaintyConfig, base_delay: int = 0, exo=None) -> list[tuple[bool, str]]:
    """(ok, one-line message) for every value of `[uncertainty]` a run cannot use; with `exo`
    (`[exo]`, an `ExoFrame`) the support ranges against the support it builds."""

    out = [
        (u.draws >= 0, "uncertainty.draws must be 0 (off) or more"),
        (
            u.aggregate in risk.AGGREGATES,
            f"uncertainty.aggregate must be one of {', '.join(risk.AGGREGATES)}",
        ),
        (0 < u.alpha <= 1, "uncertainty.alpha must be within (0, 1]"),
        (
            u.floor_over in risk.AGGREGATES,
            f"uncertainty.floor_over must be one of {', '.join(risk.AGGREGATES)}",
        ),
        (u.seed >= -1, "uncertainty.seed must be -1 (the run's) or 0 or more"),
        *(
            (0 <= getattr(u, k) < 1, f"uncertainty.{k} must be a fraction within [0, 1)")
            for k in MASS_KEYS
        ),
        (0 <= u.weak_side < 1, "uncertainty.weak_side must be a fraction within [0, 1)"),
    ]
    for key in SCALE_KEYS:
        lo, hi = getattr(u, key)
        out.append((0 < lo <= hi, f"uncertainty.{key} must be [low, high] with 0 < low <= high"))
    for key in ("frictionloss", "noise_std", "delay_periods"):
        lo, hi = getattr(u, key)
        out.append((0 <= lo <= hi, f"uncertainty.{key} must be [low, high] with 0 <= low <= high"))
    top = base_delay + u.delay_periods[1]
    out.append(
        (
            top <= control_loop.MAX_DELAY,
            f"uncertainty.delay_periods: loop.delay_periods + high = {top} passes the longest "
            f"delay line, {control_loop.MAX_DELAY} periods",
        )
    )
    lo, hi = u.support_fraction
    out.append(
        (
            u.support_fraction == MODEL_FRACTION or 0 <= lo <= hi <= 1,
            "uncertainty.support_fraction must be [low, high] with 0 <= low <= high <= 1 "
            "(or [-1, -1], the model's own)",
        )
    )
    if exo is not None:
        out += _support_checks(u, exo)
    return out


def _support_checks(u: UncertaintyConfig, exo) -> list[tuple[bool, str]]:
    """The bars' range under the bars, the harness's under a harness that has a force."""
    harness = exo.support == "harness"
    varies_fraction = u.support_fraction != MODEL_FRACTION
    return [
        (
            not (harness and u.support_stiffness != (1.0, 1.0)),
            'uncertainty.support_stiffness: [exo] support = "harness" has no spring to vary; '
            "vary uncertainty.support_fraction instead",
        ),
        (
            harness or not varies_fraction,
            'uncertainty.support_fraction: [exo] support = "bars" carries no share of the '
            "weight; vary uncertainty.support_stiffness instead",
        ),
        (
            not (harness and varies_fraction and exo.support_fraction == 0),
            "uncertainty.support_fraction: a harness of [exo] support_fraction = 0 is compiled "
            "without its force (MuJoCo's gravity compensation); give it a share above 0",
        ),
    ]


@dataclasses.dataclass(frozen=True)
class World:
    """One draw: every factor 1 and every offset 0 is the nominal model."""

    index: int
    trunk_mass: float = 1.0
    thigh_mass: float = 1.0
    shank_mass: float = 1.0
    foot_mass: float = 1.0
    exo_mass: float = 1.0
    motor_lag: float = 1.0
    damping: float = 1.0
    frictionloss: float = 0.0  # N m
    delay_periods: int = 0  # added to the loop's
    noise_std: float | None = None  # rad; None keeps the loop's
    contact_friction: float = 1.0
    contact_timeconst: float = 1.0
    support_stiffness: float = 1.0
    weak_leg: str = "left"
    weak_scale: float = 1.0
    support_fraction: float | None = None  # the harness's share; None keeps the model's

    @property
    def moves_rest(self) -> bool:
        """Whether the world rests elsewhere than the nominal model: another weight, or another
        support (its initial state is then recomputed)."""
        masses = any(getattr(self, k) != 1.0 for k in MASS_KEYS)
        return masses or self.support_stiffness != 1.0 or self.support_fraction is not None

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


# The line search's cap in a world with dry friction on its joints. The model's cap (4 trips,
# models/exo_human.xml) was measured on a model without dry friction; under `frictionloss` the C
# engine's line search stops short at it, and over 4 000 steps a world's ITAE ended up to 15 % off
# the converged solve (Newton 100, line search 50, tolerance 1e-12), while 16 trips gave the
# converged solve to 8e-7 over 20 of robust.toml's worlds (benchmarks/cpu-2026-12-25/dry-friction/).
# MJX's line search, another algorithm, already converged at 4; it runs the 16 trips too (one
# model for both engines), which cost it 6 % more time on the CPU.
DRY_FRICTION_LS_ITERATIONS = 16


def draw_worlds(u: UncertaintyConfig, seed: int, purpose: int, n: int, first: int = 0):
    """Worlds first .. first + n - 1 of (seed, purpose): each from its own generator, so a world
    is the same whoever else is drawn (a tune's worlds with `TUNING`, certify's with
    `CERTIFY`)."""
    return [_draw(u, np.random.default_rng((seed, purpose, i)), i) for i in range(first, first + n)]


def _draw(u: UncertaintyConfig, rng: np.random.Generator, index: int) -> World:
    # A fixed order of draws, one per quantity whatever its range, so a range set to its
    # nominal leaves every other quantity's draw as it was.
    values = {k: 1.0 + getattr(u, k) * rng.uniform(-1.0, 1.0) for k in MASS_KEYS}
    values.update({k: float(rng.uniform(*getattr(u, k))) for k in SCALE_KEYS})
    values["frictionloss"] = float(rng.uniform(*u.frictionloss))
    lo, hi = u.delay_periods
    values["delay_periods"] = int(rng.integers(lo, hi + 1))
    noise = float(rng.uniform(*u.noise_std))
    values["noise_std"] = noise if u.noise_std != (0.0, 0.0) else None
    values["weak_leg"] = LEGS[int(rng.integers(0, 2))]
    values["weak_scale"] = 1.0 - u.weak_side * float(rng.uniform(0.0, 1.0))
    # Drawn last: a range added later leaves every earlier quantity's draw as it was.
    share = float(rng.uniform(*u.support_fraction))
    values["support_fraction"] = share if u.support_fraction != MODEL_FRACTION else None
    return World(index, **values)


def apply(task: Task, world: World, noise_seed: int = 0) -> Task:
    """The task in `world`: a copy of its model with the world's fields (its mass-derived
    constants recomputed), its initial state at the world's rest, its loop's delay and noise;
    `task` itself is left as it is.

    Under a harness (the trunk's slide free, the trunk's gravity compensated) the harness's
    force stays the world's share of the world's whole weight: MuJoCo's gravity compensation
    is relative to its body's own weight, so the trunk's gravcomp is recomputed wherever a mass
    or the share changes (left alone, a heavier trunk would make the harness carry more, a
    heavier leg would not).

    Where the world's weight or support differs, its initial state is recomputed as the task
    was built (`addresses.initial_state` at the reference's first pose): on the bars a softer
    spring or a heavier body rests lower, and the nominal start would begin with a drop.

    Args:
        noise_seed: the encoder noise's seed where the world draws its noise (each world its
            own, so worlds do not share one noise realisation at different scales).

    Raises:
        ModelError: a group of bodies, the support's joint or the harness that the model does
            not have while its range is not the nominal (a user's model names its bodies its
            own way; `check_model` says so before any world is drawn).
    """
    m = copy.copy(task.mj_model)
    nominal_share = _harness_share(task.mj_model)
    for group, bodies in (*SEGMENTS.items(), ("exo", EXO_BODIES)):
        _scale_bodies(m, bodies, getattr(world, f"{group}_mass"), group)
    adr = task.adr
    dofs = m.jnt_dofadr[adr.joint]
    m.dof_damping[dofs] *= world.damping
    m.dof_frictionloss[dofs] += world.frictionloss
    if world.frictionloss > 0:
        m.opt.ls_iterations = max(m.opt.ls_iterations, DRY_FRICTION_LS_ITERATIONS)
    # filterexact's time constant is dynprm[0] (the 10 ms lag of the built-in motors).
    m.actuator_dynprm[adr.actuator, 0] *= world.motor_lag
    if world.weak_scale != 1.0:
        side = adr.actuator[:3] if world.weak_leg == "left" else adr.actuator[3:]
        m.actuator_gear[side, 0] *= world.weak_scale
    if m.npair:
        m.pair_friction[:, :2] *= world.contact_friction
        m.pair_solref[:, 0] *= world.contact_timeconst
    if world.support_stiffness != 1.0:
        j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, SUPPORT_JOINT)
        if j < 0:
            raise ModelError(f"uncertainty.support_stiffness: the model has no {SUPPORT_JOINT}")
        m.jnt_stiffness[j] *= world.support_stiffness
    if world.support_fraction is not None and nominal_share is None:
        raise ModelError(NO_HARNESS)
    if nominal_share is not None and world.moves_rest:
        share = nominal_share if world.support_fraction is None else world.support_fraction
        hat = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, HARNESS_BODY)
        m.body_gravcomp[hat] = share * m.body_mass.sum() / m.body_mass[hat]
    # Masses and inertias enter constants MuJoCo derives at qpos0 (invweight0, meanmass, ...).
    mujoco.mj_setConst(m, mujoco.MjData(m))
    qpos0, qvel0 = task.qpos0, task.qvel0
    if world.moves_rest:
        # The rest on the world's masses and support; the gear of the nominal motors, as
        # `addresses` reads only torque motors (a weaker side's gear does not move the rest).
        rest = copy.copy(m)
        rest.actuator_gear[:] = task.mj_model.actuator_gear
        # The start's velocities are the reference's (`task.walking_start`), whatever the world.
        qpos0, _ = addresses.initial_state(rest, task.qref[0])
    loop = task.loop
    changes = {"delay_periods": loop.delay_periods + world.delay_periods}
    if world.noise_std is not None:
        changes["noise_std"] = world.noise_std
        changes["noise_seed"] = noise_seed
    loop = dataclasses.replace(loop, **changes)
    return dataclasses.replace(task, mj_model=m, qpos0=qpos0, qvel0=qvel0, loop=loop)


def without_weak_side(world_task, nominal_model: mujoco.MjModel):
    """A world's task with its motors' gear put back to `nominal_model`'s: what its stability
    margins are linearised on (`exojax.body.addresses` and the rigs take torque motors of gear 1
    only). A weaker side's lower torque scales that joint's loop gain down, which only raises its
    gain margin; its effect on the phase margin is left out of a world's margin floor."""
    m = copy.copy(world_task.mj_model)
    m.actuator_gear[:] = nominal_model.actuator_gear
    return dataclasses.replace(world_task, mj_model=m)


def _harness_share(m: mujoco.MjModel) -> float | None:
    """The share of the model's weight its harness carries, None where it has none: the
    trunk's slide without a spring and its gravity compensated (`exojax.body.model`'s
    `[exo] support = "harness"`)."""
    hat = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, HARNESS_BODY)
    if hat < 0 or not m.ngravcomp or not addresses.legs_bear_weight(m):
        return None
    return float(m.body_gravcomp[hat] * m.body_mass[hat] / m.body_mass.sum())


def check_model(mj_model: mujoco.MjModel, u: UncertaintyConfig) -> None:
    """Refuse, before any world is drawn, a range the model gives nothing to act on: a group
    of bodies it does not have, no support slide, no harness.

    Raises:
        ModelError: one line naming the range and what the model lacks.
    """

    def has(kind, name) -> bool:
        return mujoco.mj_name2id(mj_model, kind, name) >= 0

    for group, bodies in (*SEGMENTS.items(), ("exo", EXO_BODIES)):
        if getattr(u, f"{group}_mass") and not any(
            has(mujoco.mjtObj.mjOBJ_BODY, b) for b in bodies
        ):
            raise ModelError(
                f"uncertainty.{group}_mass: the model has none of the bodies {', '.join(bodies)}"
            )
    if u.support_stiffness != (1.0, 1.0) and not has(mujoco.mjtObj.mjOBJ_JOINT, SUPPORT_JOINT):
        raise ModelError(f"uncertainty.support_stiffness: the model has no {SUPPORT_JOINT}")
    if u.support_fraction != MODEL_FRACTION and _harness_share(mj_model) is None:
        raise ModelError(NO_HARNESS)


def _scale_bodies(m: mujoco.MjModel, bodies, factor: float, group: str) -> None:
    if factor == 1.0:
        return
    ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in bodies]
    ids = [i for i in ids if i >= 0]
    if not ids:
        raise ModelError(
            f"uncertainty.{group}_mass: the model has none of the bodies {', '.join(bodies)}"
        )
    m.body_mass[ids] *= factor
    m.body_inertia[ids] *= factor


def world_seed(u: UncertaintyConfig, run_seed: int) -> int:
    """The seed the worlds are drawn from: `[uncertainty] seed`, else the run's."""
    return run_seed if u.seed < 0 else u.seed


def worlds_of(task: Task, u: UncertaintyConfig, seed: int, purpose: int, n: int, first=0):
    """(worlds, tasks): n worlds of (seed, purpose) and the task in each; world i's encoder
    noise, where it draws one, seeded by (seed, purpose, i).

    Raises:
        ModelError: a range the task's model gives nothing to act on (`check_model`).
    """
    check_model(task.mj_model, u)
    worlds = draw_worlds(u, seed, purpose, n, first)
    tasks = [apply(task, w, noise_seed=_noise_seed(seed, purpose, w.index)) for w in worlds]
    return worlds, tasks


def _noise_seed(seed: int, purpose: int, index: int) -> int:
    """A uint32 seed of its own for world `index`'s noise."""
    return int(np.random.SeedSequence((seed, purpose, index, 1)).generate_state(1)[0])
