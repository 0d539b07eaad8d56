"""A run's configuration as data: the frozen dataclasses of scalars, their constants, defaults.

`Config` holds one section per TOML table; most sections' dataclasses live with what reads them
(`exojax.body`, `exojax.core.loop`, `exojax.optim.swarm`, `exojax.control.rig`'s `ZNConfig`),
the run's own (`RunConfig`) and the cohort's (`CohortConfig`, with its modes and features) here,
so that the configuration imports nothing above its layer: `exojax.cohort.patients` reads
`CohortConfig` from here and re-exports it.
"""

from __future__ import annotations

import dataclasses

from exojax import zn
from exojax.body import anthropometry, task, trajectory
from exojax.body.model import ExoFrame, ModelSource
from exojax.body.uncertainty import UncertaintyConfig
from exojax.core import loop as control_loop
from exojax.engines.names import BACKENDS, MJX_IMPLS  # noqa: F401  (part of the config's vocabulary)
from exojax.optim import swarm

# The longest horizon a run takes, in physics steps: 2 000 s of simulated gait at the built-in
# model's 2 ms step, far past any experiment's. The reference table, the traces and the rollouts'
# buffers hold every step, so a longer horizon is a typo (cycles = 1e12) that would exhaust
# memory before the first rollout.
MAX_HORIZON_STEPS = 1_000_000
# The built-in model's physics step (`models/exo_human.xml`), which a horizon in seconds is
# counted in before the model is built; a user's model.file is counted in its own (build_task).
BUILTIN_TIMESTEP = 0.002
# The most particles, iterations, restarts, Z-N candidates and rungs, and sampled patients a run
# takes: far past any experiment's, and short of a typo (particles = 1e9) that would exhaust
# memory before the first rollout.
MAX_COUNT = 1_000_000
# A seed is a uint32: `jax.random.key` takes an int64 (2**63 and more overflow) and numpy's
# generators take no negative seed; 32 bits is the width both agree on.
SEED_MAX = 2**32 - 1


class ConfigError(ValueError):
    """A configuration that cannot be run; the message is one line for the user."""


@dataclasses.dataclass(frozen=True)
class RunConfig:
    # "per_joint": one swarm per joint kind (per joint with separate sides) sharing one rollout
    # per particle (the paper's); "cooperative": the same swarms, each particle scored with the
    # others at their bests (K times the rollouts); "joint": one swarm over all the gains (9, or
    # 18 with separate sides), scored by the total.
    mode: str = "per_joint"
    seed: int = 0
    backend: str = "auto"
    steps: int = 0  # physics steps of the horizon; 0 takes the gait's cycles
    mjx_impl: str = "jax"  # the physics MJX runs, where the backend is MJX
    # "shared": left and right joints of a kind share one gain set (3 sets, ITAE summed over the
    # legs); "separate": each joint is tuned apart on its own ITAE (6 sets), for a patient with
    # one weaker side.
    sides: str = "shared"


# The cohort's vocabulary (`python -m exojax cohort`): what is tuned for the patients, and the
# gain schedule's features.
MODES = ("per_patient", "robust", "schedule")
FEATURES = ("log_height", "log_mass", "log_period")
# The gait periods (s per cycle) a patient may have, as a height and a mass are bounded
# (`exojax.body.anthropometry`): healthy adults walk a cycle in about 1.0-1.2 s at their own pace
# and 0.8 s fast (Winter, "Biomechanics and Motor Control of Human Movement", 2009; Hausdorff,
# J. Appl. Physiol. 2001), and exoskeleton users far slower, about 0.26 m/s (Louie et al. 2015,
# J. NeuroEng. Rehabil. 12:82), some 3 s a cycle. An assumption beyond that: 4 s is the slowest
# cycle still tuned as walking; 0.4 s is a run (or a typo), 30 s standing.
PERIOD_RANGE = (0.8, 4.0)


@dataclasses.dataclass(frozen=True)
class CohortConfig:
    """`[cohort]`: who is in the cohort, who is held out, and what is tuned for them."""

    file: str = ""  # patients.csv (id, height, mass; optional period, sides); "" = sampled
    n: int = 6  # sampled patients
    seed: int = 0  # the sampling's and the split's seed
    height_range: tuple[float, float] = (1.50, 1.90)  # m
    bmi_range: tuple[float, float] = (18.5, 30.0)  # kg/m^2
    mass_max: float = 100.0  # kg
    period_range: tuple[float, float] = (1.6, 2.6)  # s per gait cycle
    holdout: float = 0.33  # fraction held out (at least one patient where it is above 0)
    holdout_file: str = ""  # a second CSV of held-out patients instead of the fraction
    modes: tuple[str, ...] = MODES
    robust: str = "mean"  # "mean" | "max" | "cvar" over the training patients
    alpha: float = 0.1  # CVaR's tail fraction
    max_error_deg: float = 15.0  # the headline's limit on a held-out patient's max error (deg)
    duration_s: float = 0.0  # every patient's horizon; 0 = gait cycles x the longest period
    schedule_features: tuple[str, ...] = FEATURES  # besides the intercept


@dataclasses.dataclass(frozen=True)
class CertifyConfig:
    """`[certify]`: how many unseen worlds a gain set is certified on and what a world must meet
    (`exojax.certify`); the worlds come from `[uncertainty]`'s ranges."""

    draws: int = 1000  # fresh worlds; --draws replaces it
    seed: int = -1  # the worlds' seed; -1: the run's (drawn apart from a tune's worlds)
    max_error_deg: float = 15.0  # the most a joint may leave its reference, deg
    no_divergence: bool = True  # a diverged rollout fails
    max_saturation: float = 0.1  # the largest fraction of steps a command may sit at its limit
    min_gain_margin_db: float = 0.0  # the margins' floors (with --margins); 0: none
    min_phase_margin_deg: float = 0.0
    # 0: every world on the config's subject (or the gains'); N > 0: the worlds spread over N
    # subjects drawn by the cohort's sampler ([cohort]'s ranges, the worlds' seed), world i on
    # subject i mod N, each on its own model, gait period and closed gait, at one horizon.
    subjects: int = 0


@dataclasses.dataclass(frozen=True)
class Config:
    run: RunConfig = RunConfig()
    subject: anthropometry.Subject = anthropometry.Subject()
    gait: trajectory.GaitConfig = trajectory.GaitConfig()
    control: task.ControlConfig = task.ControlConfig()
    loop: control_loop.LoopConfig = control_loop.LoopConfig()
    swarm: swarm.SwarmConfig = swarm.SwarmConfig()
    zn: zn.ZNConfig = zn.ZNConfig()
    exo: ExoFrame = ExoFrame()
    model: ModelSource = ModelSource()
    cohort: CohortConfig = CohortConfig()
    uncertainty: UncertaintyConfig = UncertaintyConfig()
    certify: CertifyConfig = CertifyConfig()


def default_config() -> Config:
    return Config()


def subject_is_default(config: Config) -> bool:
    return config.subject == anthropometry.Subject()
