"""A finished tune's result.json: the chosen set's gains and ITAE beside Z-N's, which candidate
it was, the engine and why, the subject it was tuned for, the controller it was tuned in, its
stability margins, the margin floor it was held to and whether it meets a floor, the search box
and the gains at its bounds, its foot loading and chatter (`loading`), and where a floor under
the steps at a torque limit held it, whether it meets that floor (`limit_check`)."""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from exojax import config as cfg
from exojax.body.task import Task
from exojax.control import disk_margins, margin_floor, margins
from exojax.core import gainset, loading, metrics, pid
from exojax.core.joints import GAIN_NAMES, JOINT_KINDS, JOINT_NAMES
from exojax.engines.choice import device_name
from exojax.engines.mujoco import rollout as rollout_mujoco
from exojax.optim import search_space
from exojax.runs import gains_files
from exojax.tuning import zn_stage


def controller(task: Task) -> dict:
    """The controller the gains were tuned in, beyond the gains: what a robot must reproduce."""
    joint = mujoco.mjtObj.mjOBJ_JOINT
    out = {
        "control_period_s": task.control_dt,
        "physics_step_s": task.dt,
        # The filter's Tf where it is not tuned; where it is, the centre of its search, each
        # group's tuned Tf under result.json's own `derivative_tau_s`.
        "derivative_tau_s": task.control.derivative_tau,
        "derivative_tau_tuned": task.control.tune_derivative_tau,
        "objective": task.control.objective,
        "effort_weight": task.control.weight_of_effort,
        # The loop the gains were tuned in (exojax.core.loop): rate, delay, encoder, noise.
        "loop": dataclasses.asdict(task.loop),
        # The law a controller update runs (exojax.core.pid): "exojax" or "ros2".
        "law": task.control.law,
        "antiwindup": (
            task.control.antiwindup_strategy
            if task.control.law == "ros2"
            else "conditional_integration"
        ),
        "torque_limit_nm": dict(zip(JOINT_NAMES, map(float, task.adr.torque_limit), strict=True)),
        # The robot's own joint names (a user's MJCF names them), role by role.
        "joint_names": {
            role: mujoco.mj_id2name(task.mj_model, joint, int(j))
            for role, j in zip(JOINT_NAMES, task.adr.joint, strict=True)
        },
    }
    if task.control.law == "ros2":
        # control_toolbox Pid's parameters beyond the gains, by their pid_controller names:
        # the clamps per joint (None: unbounded, control_toolbox's +-inf), and a
        # tracking_time_constant of 0 meaning control_toolbox's default from the gains.
        law, limit = task.control.pid_law, np.asarray(task.adr.torque_limit, dtype=float)
        u_min, u_max = pid.u_bounds(law, limit)
        out["ros2"] = {
            "antiwindup_strategy": law.antiwindup,
            "tracking_time_constant": law.tracking_time_constant,
            "i_clamp_min": float(law.i_clamp_min) if np.isfinite(law.i_clamp_min) else None,
            "i_clamp_max": float(law.i_clamp_max) if np.isfinite(law.i_clamp_max) else None,
            "u_clamp_min": dict(zip(JOINT_NAMES, map(float, u_min), strict=True)),
            "u_clamp_max": dict(zip(JOINT_NAMES, map(float, u_max), strict=True)),
            "error_deadband": law.error_deadband,
            # pid_controller's interfaces: the derivative term's error (exojax.core.pid.Law).
            "reference_and_state_interfaces": list(task.control.reference_and_state_interfaces),
            "derivative": (
                "the velocity error: the reference's velocity less the joint's measured velocity"
                if law.velocity
                else "the raw difference of the error over the control period, no filter"
            ),
        }
    return out


def finished_result(
    config, task, choice, gains, itae, zn_itae, zn_result, wall_s, final_set: str
) -> dict:
    """result.json's content for the chosen set: `make_result`'s, then which candidate it was,
    why the engine, the controller it was tuned in, its stability margins and its `loading`."""
    result = make_result(config, choice.backend, gains, itae, zn_itae, zn_result, wall_s)
    result["final_set"] = final_set
    result["backend_why"] = choice.reason
    result["controller"] = controller(task)
    result.update(stability_margins(task, config, gains))
    floor = margin_floor.floor_of(task.control)
    if floor.on:
        result["margin_floor"] = floor_record(floor, result["margins"])
    result["margin_check"] = margin_check(floor, result["margins"])
    tr = rollout_mujoco.traces(task, np.asarray(gains, float))
    result["loading"] = loading.block(tr, config.gait.period, task.adr.torque_limit, JOINT_NAMES)
    if task.control.max_limit_fraction > 0:
        result["limit_check"] = limit_check(task, tr["ctrl"], len(gains))
    return result


def loading_block(config: cfg.Config, task: Task, gains) -> dict:
    """The chosen set's `loading` block (`exojax.core.loading`): what the feet carry and how its
    command chatters, from its C-engine traces (the verification engine, whichever engine
    tuned) on the evaluation noise stream."""
    tr = rollout_mujoco.traces(task, np.asarray(gains, float))
    return loading.block(tr, config.gait.period, task.adr.torque_limit, JOINT_NAMES)


def limit_check(task: Task, ctrl, groups: int) -> dict:
    """result.json's `limit_check` of a run held to `[control] max_limit_fraction`: each joint's
    fraction of the horizon's steps at its torque limit (`metrics.at_limit`), counted over the
    whole horizon as the tuner counts it (the `loading` block's `torque_limit_fraction` leaves
    out the first cycle), from the chosen set's C-engine command `ctrl` (T, 6); each gain
    group's factor on its score (1 where met); whether every joint meets the floor."""
    floor = float(task.control.max_limit_fraction)
    ctrl = np.asarray(ctrl, float)
    fraction = metrics.at_limit(ctrl, task.adr.torque_limit).mean(axis=0)
    factor = metrics.limit_factor(metrics.worse_of_sides(fraction, groups), floor)
    return {
        "max_limit_fraction": floor,
        "fraction": dict(zip(JOINT_NAMES, map(float, fraction), strict=True)),
        "factor": dict(zip(gainset.group_names(groups), map(float, factor), strict=True)),
        "met": bool((fraction <= floor).all()),
    }


def floor_record(floor: margin_floor.Floor, by_group: dict) -> dict:
    """result.json's `margin_floor`: the floor the run was held to and whether the chosen set
    meets it, judged by its own margins (`margins`: refined crossings, every loop stable)."""
    return {
        "min_gain_margin_db": floor.min_gain_margin_db,
        "min_phase_margin_deg": floor.min_phase_margin_deg,
        "met": not margins.flags(by_group, floor.min_gain_margin_db, floor.min_phase_margin_deg),
    }


def margin_check(floor: margin_floor.Floor, by_group: dict) -> dict:
    """result.json's `margin_check`, written for every run: whether the chosen set meets a
    stability-margin floor, judged as `floor_record` judges it. The floor is the run's own where
    `[control]` sets one (`held_to_floor` true), else the usual design floor of 6 dB and 30 deg
    (Franklin, Powell and Emami-Naeini, "Feedback Control of Dynamic Systems"; `margins`'
    MIN_GAIN_MARGIN_DB and MIN_PHASE_MARGIN_DEG), which the run was not tuned to
    (`held_to_floor` false): a set that misses it is still written, and the tune says so."""
    held = floor.on
    gm = floor.min_gain_margin_db if held else margins.MIN_GAIN_MARGIN_DB
    pm = floor.min_phase_margin_deg if held else margins.MIN_PHASE_MARGIN_DEG
    return {
        "min_gain_margin_db": float(gm),
        "min_phase_margin_deg": float(pm),
        "met": not margins.flags(by_group, gm, pm),
        "held_to_floor": held,
    }


def stability_margins(task: Task, config: cfg.Config, gains) -> dict:
    """{"margins": per gain group, "margin_flags": lines, "disk_margins": the six-joint loop's}:
    the set's stability margins (see `exojax.control.margins`), each joint's loop linearised at
    poses of the configured gait, and the disk margins of the six joints' loop at the same poses,
    coupled and loop-at-a-time (`exojax.control.disk_margins`)."""
    found = margins.of_task(task, gains, config.gait.period, config.zn)
    return {
        "margins": found,
        "margin_flags": margins.flags(found),
        "disk_margins": disk_margins.of_task(task, gains, config.gait.period, config.zn),
    }


def make_result(config, backend, tuned, itae, zn_itae, zn_result, wall_s) -> dict:
    """result.json's content. Shared sides: gains and ITAE by joint kind (the contract's keys);
    separate sides: by joint, with `"sides": "separate"`. Z-N is by kind either way, its ITAE
    there summed over the legs. "subject": whom the gains were tuned for
    (`gains_files.subject_block`)."""
    zn_itae = np.asarray(zn_itae, float)
    zn_by_kind = metrics.per_kind(zn_itae) if len(zn_itae) == 6 else zn_itae
    tuned_set = gainset.from_array(tuned)
    result = {
        "method": config.swarm.method,
        "mode": config.run.mode,
        "backend": backend,
        "device": device_name(backend),
        "gains": tuned_set.to_dict(),
        "itae": gainset.named(itae, total=True),
        "zn": {
            kind: dict(zn_result[kind], itae=float(zn_by_kind[i]))
            for i, kind in enumerate(JOINT_KINDS)
        },
        "zn_itae": gainset.named(zn_itae, total=True),
        "iterations": config.swarm.iterations,
        "particles": config.swarm.particles,
        "restarts": config.swarm.restarts,
        "seed": config.run.seed,
        "wall_s": wall_s,
        "search_box": search_box(config.swarm, config.control.tau_bounds),
        "at_bound": at_bound(config, tuned, zn_result),
        "above_zn": above_zn(itae, zn_itae),
    }
    if tuned_set.derivative_tau is not None:
        # Beside the gains, whose entries keep their kp, ki, kd: each group's tuned filter Tf.
        result[gainset.TAU_KEY] = tuned_set.tau_dict()
    if config.run.sides == "separate":
        result["sides"] = "separate"
    # Whom the gains were tuned for: `exojax evaluate` simulates them for this subject.
    result["subject"] = gains_files.subject_block(config, config.run.sides)
    return result


def search_box(swarm_config, tau_bounds=None) -> dict:
    """The box the gains were searched in, as factors of the Z-N gains; with the filter's Tf
    tuned, its box in s (`derivative_tau_s`)."""
    if swarm_config.space == "linear":
        return {"space": "linear", "low": 0.0, "high": swarm_config.bound_scale}
    box = {"space": "log", "low": swarm_config.bound_low, "high": swarm_config.bound_high}
    if tau_bounds is not None:
        box["derivative_tau_s"] = [float(tau_bounds[0]), float(tau_bounds[1])]
    return box


def at_bound(config: cfg.Config, tuned, zn_result: dict) -> list[list[str]]:
    """`[group, gain]` for every tuned gain within 2 % of its box's bound (see
    `search_space.at_bound`): the optimum may lie outside the box. A tuned filter Tf at its
    bound is `[group, "derivative_tau"]`."""
    groups = len(tuned)
    tau_bounds = config.control.tau_bounds if np.shape(tuned)[-1] == 4 else None
    center = zn_stage.zn_centre(zn_result, groups)
    if tau_bounds is not None:
        center = zn_stage.with_tau(center, config.control)
    lower, upper = search_space.bounds(np.asarray(center, float), config.swarm, tau_bounds)
    near = np.logical_or(*search_space.at_bound(np.asarray(tuned, float), lower, upper))
    names = (*GAIN_NAMES, "derivative_tau")
    return [
        [group, gain]
        for group, row in zip(gainset.group_names(groups), near, strict=True)
        for gain, flag in zip(names, row, strict=False)
        if flag
    ]


def above_zn(itae, zn_itae) -> list[str]:
    """The groups (joint kinds, or joints) whose tuned ITAE ends above their Z-N ITAE: the final
    set is chosen by its total, so one group may pay for another."""
    names = gainset.group_names(len(itae))
    return [n for n, t, z in zip(names, itae, zn_itae, strict=True) if float(t) > float(z)]
