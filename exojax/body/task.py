"""What a rollout needs, prepared once on the host: the model, its addresses, the reference and
the initial state. Both backends take a `Task` and obey one contract:

    evaluate(task, gains (P, K, 3)) -> ITAE (P, K), +inf for a diverged particle
    traces(task, gains (K, 3)) -> t, qref, q, ctrl, tau, ... for one gain set

K is 3 (a gain set per joint kind, shared by both legs, ITAE summed over the legs) or 6 (one per
joint, `exojax.JOINT_NAMES` order).

Sample k is taken at t_k = k dt, before physics step k; the command at the motor over that step
is the one the loop (`exojax.core.loop`) holds there: with the loop's defaults, the command
computed from sample k itself. ITAE integrates the T samples of the TRUE angle by the
trapezoidal rule; the effort, the integral of (u / u_max)^2 dt per joint, sums the held command
over the steps.
"""

from __future__ import annotations

import copy
import dataclasses

import mujoco
import numpy as np

from exojax.body import addresses, gait_closure, gait_file, model, trajectory
from exojax.core import loop as control_loop
from exojax.core import metrics, pid

OBJECTIVES = ("itae", "itae+effort")
EFFORT_WEIGHT = 0.1  # rad s^2 per s of effort, see ControlConfig (docs/hardware-loop.md: its scale)


@dataclasses.dataclass(frozen=True)
class ControlConfig:
    derivative_tau: float = 0.005  # s, derivative filter time constant (assumption)
    max_error: float = metrics.DIVERGED_ERROR  # rad: beyond it a rollout has diverged
    # What a swarm minimises per joint: "itae", or "itae+effort", ITAE plus effort_weight times
    # the effort, the integral of (u / u_max)^2 dt. A joint held at its torque limit over the
    # paper's 8 s horizon has an effort of 8 s; effort_weight in rad s^2 per s of effort.
    objective: str = "itae"
    effort_weight: float = EFFORT_WEIGHT
    # A floor under the tuned set's stability margins (exojax.control.margin_floor): a joint kind
    # whose loops fall below it has its fitness multiplied by a factor growing with the shortfall.
    # 0 switches a floor off; 6 dB and 30 deg are the usual design floors (exojax.control.margins).
    min_gain_margin_db: float = 0.0
    min_phase_margin_deg: float = 0.0
    # How hard the floors hold: the factor's growth per unit of relative shortfall
    # (exojax.control.margin_floor's WEIGHT, 10, by default); larger holds a set nearer the floor.
    margin_floor_weight: float = 10.0
    # A floor under the steps at a torque limit (exojax.core.metrics.limit_factor): a joint kind
    # whose worse joint spends more than this fraction of the horizon's steps at its limit has
    # its score multiplied by a factor growing with the excess, in every engine. 0: off.
    max_limit_fraction: float = 0.0
    # The law a controller update runs (exojax.core.pid): "exojax", the derivative through the
    # first-order filter of derivative_tau (the paper's); "ros2", control_toolbox's Pid as
    # ros2_controllers' pid_controller runs it: the raw difference of the error over the period,
    # i_term += Ki e dt after the command, i_clamp_*, u_clamp_* and antiwindup_strategy.
    law: str = "exojax"
    # "ros2": "none", "conditional_integration" or "back_calculation"
    antiwindup_strategy: str = "none"
    tracking_time_constant: float = 0.0  # s, back_calculation's; 0: sqrt(Kd/Ki), Kp/Ki if Kd = 0
    i_clamp_min: float = 0.0  # N m, i_term's lower bound (0 or less); 0: none (-inf)
    i_clamp_max: float = 0.0  # N m, i_term's upper bound (0 or more); 0: none (+inf)
    u_clamp_min: float = 0.0  # N m, the command's lower bound; 0: minus the torque limit
    u_clamp_max: float = 0.0  # N m, the command's upper bound; 0: the actuator's torque limit
    error_deadband: float = pid.EPSILON  # rad, |e| within it holds i_term (control_toolbox's)
    # "ros2": pid_controller's reference_and_state_interfaces. ["position"]: the derivative term
    # on the error's difference over the period; ["position", "velocity"]: on the velocity error,
    # the reference's velocity (`Task.vref`) less the joint's measured velocity.
    reference_and_state_interfaces: tuple[str, ...] = pid.POSITION
    # The "exojax" law's filter time constant tuned with the gains (as MATLAB's tunablePID tunes
    # Tf): each gain group's Tf a fourth coordinate of the search, centred on derivative_tau and
    # searched in log space within derivative_tau_bounds (s). False: derivative_tau for every
    # joint, the gains alone tuned.
    tune_derivative_tau: bool = False
    derivative_tau_bounds: tuple[float, float] = (0.0005, 0.02)

    @property
    def tau_bounds(self) -> tuple[float, float] | None:
        """The box of the tuned filter time constant (s), None where it is not tuned."""
        if not self.tune_derivative_tau:
            return None
        low, high = self.derivative_tau_bounds
        return float(low), float(high)

    @property
    def pid_law(self) -> pid.Law:
        """The law and its parameters as the loops read them."""
        return pid.law_of(self)

    @property
    def weight_of_effort(self) -> float:
        """The effort's weight in the score: effort_weight where the objective counts it, else 0."""
        return self.effort_weight if self.objective == "itae+effort" else 0.0


def default_control_config() -> ControlConfig:
    return ControlConfig()


@dataclasses.dataclass(frozen=True, eq=False)
class Task:
    mj_model: mujoco.MjModel
    adr: addresses.Addresses
    qref: np.ndarray  # (T, 6) rad
    qpos0: np.ndarray  # (nq,)
    qvel0: np.ndarray  # (nv,)
    control: ControlConfig
    loop: control_loop.LoopConfig = control_loop.LoopConfig()
    # (T', 6) rad/s, the reference's velocity at the samples of qref (T' >= T: a task cut short by
    # replacing qref keeps reading its first T rows); what the velocity form of the ros2 law
    # reads as v_ref. None only for a task built without one (the velocity form refuses it).
    vref: np.ndarray | None = None

    @property
    def velocity_reference(self) -> np.ndarray:
        """(T, 6) rad/s, the reference's velocity at the samples of qref (`vref`).

        Raises:
            ValueError: the task holds none, or fewer rows than its horizon.
        """
        if self.vref is None or len(self.vref) < self.steps:
            raise ValueError("the task holds no reference velocity for its horizon")
        return self.vref[: self.steps]

    @property
    def velocity_noise_on(self) -> bool:
        """Whether the measurement noise table holds the velocity's columns too (`noise`)."""
        return self.loop.velocity_noise_std > 0

    @property
    def dt(self) -> float:
        """s, the physics step."""
        return float(self.mj_model.opt.timestep)

    @property
    def control_dt(self) -> float:
        """s, the controller's period: loop.control_every physics steps."""
        return self.loop.control_every * self.dt

    @property
    def control_updates(self) -> int:
        """The controller's updates over the horizon (update n at physics step n control_every)."""
        return control_loop.control_updates(self.steps, self.loop.control_every)

    def noise(self, stream: int = control_loop.EVALUATION_STREAM) -> np.ndarray:
        """The measurement noise of `stream`: (control_updates, 6) rad of the angle; (0, 6)
        without noise. With `[loop] velocity_noise_std`, (control_updates, 12): the angle's
        (zeros where noise_std is 0) and then the velocity's, rad/s, each from its own table
        (`control_loop.velocity_noise_table`), so the angle's numbers stay those of today."""
        angle = control_loop.noise_table(self.loop, self.control_updates, stream)
        if not self.velocity_noise_on:
            return angle
        if not len(angle):
            angle = np.zeros((self.control_updates, 6))
        velocity = control_loop.velocity_noise_table(self.loop, self.control_updates, stream)
        return np.concatenate([angle, velocity], axis=1)

    @property
    def noise_shape(self) -> tuple[int, int]:
        """The shape of `noise(stream)` for any stream."""
        noisy = self.loop.noise_std > 0 or self.velocity_noise_on
        return (self.control_updates if noisy else 0, 12 if self.velocity_noise_on else 6)

    @property
    def steps(self) -> int:
        return len(self.qref)

    @property
    def times(self) -> np.ndarray:
        return np.arange(self.steps) * self.dt


def make_task(
    mj_model: mujoco.MjModel,
    gait: trajectory.GaitConfig | None = None,
    control: ControlConfig | None = None,
    steps: int | None = None,
    cycle: trajectory.GaitCycle | None = None,
    loop: control_loop.LoopConfig | None = None,
    leg: gait_closure.Leg | None = None,
) -> Task:
    """Prepare a tracking task on `mj_model` (its six joints follow the gait reference).

    Args:
        loop: the loop around the law (`exojax.core.loop`); its timestep, where set, is the
            physics step of a copy of `mj_model` (the model given is left as it is).
        cycle: the walking cycle; None reads the one `gait` names (its file, or the built-in
            normative cycle). Either way it is checked against the model's joint ranges.
        leg: the model's leg (`gait_closure.leg_of` the subject), which `gait.close` closes
            the cycle on (then required); the closed cycle is checked against the ranges too.

    Raises:
        gait_file.GaitError: a gait file that cannot be read, a cycle outside the ranges, or
            (`gait.close`) one that cannot be closed within `gait_closure`'s bounds.
        ModelError: at the reference's first pose a foot starts inside the floor (a model
            without the built-in support starts where its file puts it, so nothing lifts it).
    """
    gait = gait or trajectory.default_gait_config()
    loop = loop or control_loop.default_loop_config()
    if loop.timestep and loop.timestep != mj_model.opt.timestep:
        mj_model = copy.copy(mj_model)
        mj_model.opt.timestep = loop.timestep
    adr = addresses.addresses(mj_model)
    # A joint without limits has range (0, 0) in MuJoCo: it bounds nothing.
    limited = mj_model.jnt_limited[adr.joint].astype(bool)[:, None]
    ranges = np.where(limited, mj_model.jnt_range[adr.joint], [-np.inf, np.inf])
    if cycle is None:
        cycle = gait_file.cycle_for(gait, ranges)
    else:
        gait_file.check_ranges(cycle, ranges, "the gait cycle")
    if gait.close:
        if leg is None:
            raise model.ModelError("gait.close needs the built-in model's leg to close the gait on")
        closure = gait_closure.closed(cycle, leg, clearance=gait.clearance)
        if closure.unmet:
            raise gait_file.GaitError(
                f"gait.close: {gait.file or 'the normative cycle'} does not close on this model "
                f"within the bounds: {'; '.join(closure.unmet)} (set gait.close = false, or a "
                "lower gait.clearance)"
            )
        cycle = closure.cycle
        gait_file.check_ranges(cycle, ranges, "the gait cycle closed on the model")
    else:
        closure = None
    spring = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_TENDON, model.SUPPORT_SPRING)
    if spring >= 0:
        if closure is None:
            raise model.ModelError(
                "exo.harness_stiffness needs gait.close = true: the spring rests at the closed "
                "gait's mean waist height"
            )
        mj_model = copy.copy(mj_model)  # the rest height is this gait's: the model given stays
        mj_model.tendon_lengthspring[spring] = support_spring_rest(mj_model, adr, closure)
    qref = trajectory.reference_table(gait, cycle, mj_model.opt.timestep, steps)
    # The velocity of the very reference tracked (the closed cycle's where gait.close corrects
    # it: itself a table played by the same spline), at the same samples.
    vref = trajectory.velocity_table(gait, cycle, mj_model.opt.timestep, steps)
    qpos0, qvel0 = addresses.initial_state(mj_model, qref[0])
    if closure is not None and addresses.legs_bear_weight(mj_model):
        qvel0 = walking_start(mj_model, adr, closure, gait.period, vref[0])
    _check_clear_of_floor(mj_model, adr, qpos0)
    control = control or default_control_config()
    return Task(mj_model, adr, qref, qpos0, qvel0, control, loop, vref)


# The solver run to convergence: the yardstick a model's solver cap is measured against
# (models/README.md, "Solver options"; benchmarks/solver_accuracy.py).
CONVERGED_SOLVER = {"iterations": 100, "ls_iterations": 50, "tolerance": 1e-12}


def converged(task: Task) -> Task:
    """`task` on a copy of its model whose solver runs to convergence (`CONVERGED_SOLVER`)."""
    mj_model = copy.copy(task.mj_model)
    for key, value in CONVERGED_SOLVER.items():
        setattr(mj_model.opt, key, value)
    return dataclasses.replace(task, mj_model=mj_model)


def support_spring_rest(
    mj_model: mujoco.MjModel, adr: addresses.Addresses, closure: gait_closure.Closure
) -> float:
    """The harness spring's rest (`ExoFrame.harness_stiffness`), in trunk_z's coordinate: the
    closed gait's mean waist height, so that over a cycle walked as the reference walks it the
    spring's force averages zero and the harness carries its `support_fraction`, as without it."""
    mj_data = mujoco.MjData(mj_model)
    mj_data.qpos[:] = mj_model.qpos0
    mj_data.qpos[adr.trunk_z_qpos] = 0.0
    mujoco.mj_kinematics(mj_model, mj_data)
    # closure.trunk_z is the hip axis's height (the waist's), which trunk_z moves one for one.
    hip = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_JOINT, "hip_l")
    return float(np.mean(closure.trunk_z) - mj_data.xanchor[hip, 2])


def walking_start(
    mj_model: mujoco.MjModel,
    adr: addresses.Addresses,
    closure: gait_closure.Closure,
    period: float,
    joint_velocity: np.ndarray,
) -> np.ndarray:
    """qvel at the reference's first sample for a body that walks it: the joints at the
    reference's velocity, the waist at the closed cycle's (its slope at the left heel strike over
    the period), the trunk's pitch at rest.

    The reference starts mid-walk (phase 0 is a heel strike at walking speed), so a body on its
    feet started at rest must first be pushed to that speed by its stance leg, against a
    reference that already expects it there: on the loaded default subject its waist stayed
    within 0.4 m of its start for the first two cycles and the stance hip sat at its torque
    limit (models/README.md, "Reference gait"). Under the bars the legs hang and the body starts
    at rest as before.
    """
    qvel0 = np.zeros(mj_model.nv)
    qvel0[adr.qvel] = joint_velocity
    for name, slope in zip(("trunk_x", "trunk_z"), closure.waist_slope, strict=True):
        j = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_JOINT, name)
        if j >= 0:
            qvel0[mj_model.jnt_dofadr[j]] = slope / period
    return qvel0


def _check_clear_of_floor(mj_model: mujoco.MjModel, adr: addresses.Addresses, qpos0) -> None:
    if not len(adr.floor_pairs):
        return
    mj_data = mujoco.MjData(mj_model)
    mj_data.qpos[:] = qpos0
    mujoco.mj_kinematics(mj_model, mj_data)
    dist, geom = addresses.floor_clearance(mj_model, mj_data, adr)
    if dist < 0:
        name = addresses.name_of(mj_model, mujoco.mjtObj.mjOBJ_GEOM, geom)
        raise model.ModelError(
            f"at the gait's first pose geom {name!r} starts {-dist * 1e3:.1f} mm inside the "
            "floor: place the model higher in its file"
        )
