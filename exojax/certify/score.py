"""A gain set on N unseen worlds: each world's metrics, whether it passes, the pass rate and its
bound. Pure: no file is read or written here (`exojax.certify.report` writes them).

The worlds are `exojax.body.uncertainty`'s, drawn from (seed, `CERTIFY`, i): never those a tune
drew (`TUNING`), whatever the seeds, and the first n of a larger draw are the same n worlds. Each
world is simulated once, on the evaluation noise stream, on one of two engines:
- the C engine (the default): in batches over every core, each world on its own compiled model
  (`mujoco.batch.Batch.set_models`, as the cohort's patients are);
- MJX: the N worlds as one batch of scenarios (`exojax.engines.mjx.scenarios`, the batch a robust
  tune scores its worlds in and a cohort its patients), split over every local device, the
  metrics reduced inside the rollout's scan (`rollout_mjx.make_rollout(stats=True)`), so only
  (N, 6) numbers come back; worlds of their own loop (delay, noise) stay on the C engine.
Per world:
- ITAE: the objective as a tune scores it, summed over the gain groups (+inf diverged);
- max error: the largest |reference - angle| of any joint at any sample, deg;
- diverged: the rollout left the reference past `[control] max_error`, or failed;
- saturation: the fraction of samples at which some joint's command sits at its torque limit
  (|u| >= 0.999 u_max, `exojax.core.metrics.at_limit`, as the loading block and the engines
  count it);
- with `margins`, the worst gain and phase margin of the world's linearised loops
  (`exojax.control.margins`; a linearisation per world, so off by default).
A world passes where every criterion of `[certify]` holds. With k of n passing, the rate's
one-sided 95 % lower bound is Clopper & Pearson's (1934, Biometrika 26:404;
`exojax.core.risk.clopper_pearson_lower`): n = 10 all passing bounds it at 0.741, n = 1000 all
passing at 0.997.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from exojax.body import uncertainty
from exojax.config import Config, build_task, require_mjx_impl
from exojax.core import metrics as core_metrics
from exojax.core import risk
from exojax.engines import choice as engine_choice
from exojax.engines.mujoco import rollout as rollout_mujoco

# Worlds simulated together, recorded without the replay state (the loading traces' fields,
# which certify does not read): 20 float64s a world a step on the built-in model instead of 140.
# The recording call's peak (tracemalloc, 16 worlds x 1000 steps): 5.9 MB without them, 50 MB
# with, so about 94 MB instead of 800 MB for a chunk of 64 worlds over 4000 steps.
CHUNK = 64
# Worlds of one MJX call. A world's arrays are its model's stacked leaves (about 3 kB), the
# rollout's carry (one mjx.Data, about 13 kB) and the step's temporaries, none of them per step
# of the horizon (the scan keeps no trace): 1000 worlds of 200 steps peaked at 4 GB resident on
# the CPU, program and compiler included, so 1000 worlds are one call on a 78 GiB card. Past
# this count the worlds run in calls of this many each (about 16 GB at that rate), one stacked
# batch and one compile a call.
MJX_CHUNK = 4096
CONFIDENCE = 0.95
WORST_LISTED = 10
METRICS = ("itae", "max_error_deg", "diverged", "saturation")


def world_metrics(tasks, gains: np.ndarray, nthread: int = 0, chunk: int = CHUNK) -> dict:
    """Each world's metrics of one gain set (K, 3): {"itae", "max_error_deg", "diverged",
    "saturation"}, arrays (n,), world i on tasks[i] (one structure, step and horizon)."""
    gains = np.asarray(gains, float)
    out = {k: [] for k in METRICS}
    for start in range(0, len(tasks), chunk):
        part = tuple(tasks[start : start + chunk])
        n = len(part)
        score, rec = rollout_mujoco.record_batch(
            part, np.arange(n), np.repeat(gains[None], n, 0), nthread, replay=False
        )
        qref = np.stack([t.qref for t in part], axis=1)  # (T, n, 6)
        limit = np.stack([t.adr.torque_limit for t in part])  # (n, 6)
        error = np.abs(qref - rec["q"])
        # At the limit as the loading block and the engines count it (`metrics.at_limit`).
        at_limit = core_metrics.at_limit(rec["ctrl"], limit)
        itae = score.sum(axis=-1)
        out["itae"].append(itae)
        out["max_error_deg"].append(np.degrees(np.nanmax(error, axis=(0, 2))))
        out["diverged"].append(~np.isfinite(itae))
        out["saturation"].append(at_limit.any(axis=-1).mean(axis=0))
    return {k: np.concatenate(v) for k, v in out.items()}


def world_metrics_mjx(
    tasks,
    gains: np.ndarray,
    impl: str = "jax",
    chunk: int = MJX_CHUNK,
    precision: str = "float32",
) -> tuple[dict, dict]:
    """`world_metrics` on MJX, and the seconds it took: ({"itae", "max_error_deg", "diverged",
    "saturation"} arrays (n,), {"put_s", "compile_s", "run_s"} summed over the calls).

    World i is scenario i of one batch (particle axis 1), `tasks` all of one loop. `precision`
    "float64" runs JAX's kernels in double precision, as the C engine does (`MJX_PRECISIONS`).

    Raises:
        ScenarioError: worlds of their own loop (delay, noise), which one MJX program cannot run.
        ValueError: a precision not in `MJX_PRECISIONS`, or float64 on Warp's kernels.
    """
    # MJX loads only where it runs.
    import jax  # noqa: PLC0415

    if precision not in MJX_PRECISIONS or (precision == "float64" and impl != "jax"):
        raise ValueError(f"precision {precision!r} with impl {impl!r}: {MJX_FLOAT64_ONLY_JAX}")
    with jax.enable_x64(precision == "float64"):
        return _world_metrics_mjx(tasks, gains, impl, chunk)


# MJX's precisions. In float32 a world that sits at a torque limit or sticks in dry friction
# amplifies the last digits over a horizon: on the CPU, over 20 of robust.toml's worlds x 4 000
# steps, MJX matched the C engine to 1e-3 in 18 and was 2.6 % off in one at a limit on 83 % of its
# samples; in float64 that world matched to 6e-8 (benchmarks/cpu-2026-12-25/dry-friction/).
MJX_PRECISIONS = ("float32", "float64")
MJX_FLOAT64_ONLY_JAX = 'float64 runs on JAX\'s kernels only (run.mjx_impl = "jax")'


def _world_metrics_mjx(tasks, gains: np.ndarray, impl: str, chunk: int) -> tuple[dict, dict]:
    from exojax.engines import scenarios  # noqa: PLC0415
    from exojax.engines.mjx import scenarios as scenarios_mjx  # noqa: PLC0415

    gains = np.asarray(gains, float)
    out = {k: [] for k in METRICS}
    seconds = dict.fromkeys(("put_s", "compile_s", "run_s"), 0.0)
    for start in range(0, len(tasks), chunk):
        part = scenarios.stack(tasks[start : start + chunk])
        if scenarios.loops_differ(part.tasks):
            raise scenarios.ScenarioError(MJX_ONE_LOOP)
        n = len(part)
        began = time.perf_counter()
        score = scenarios_mjx.make_evaluator(part, impl, batch=1, stats=True)
        seconds["put_s"] += time.perf_counter() - began
        grid = np.broadcast_to(gains, (n, 1, *gains.shape))
        (itae, worst, limited), took = score.timed(grid)
        for key, value in took.items():
            seconds[key] += value
        itae = itae[:, 0].sum(axis=-1)
        out["itae"].append(itae)
        out["max_error_deg"].append(np.degrees(worst[:, 0].max(axis=-1)))
        out["diverged"].append(~np.isfinite(itae))
        out["saturation"].append(limited[:, 0] / part.steps)
    return {k: np.concatenate(v) for k, v in out.items()}, seconds


MJX_ONE_LOOP = (
    "uncertainty.delay_periods and uncertainty.noise_std give each world its own loop, which "
    "MJX cannot batch: certify them with --backend mujoco, or keep them nominal"
)


def world_margins(tasks, gain_set, period: float, zn_config) -> dict:
    """Each world's worst gain margin (dB) and phase margin (deg) over its groups, and whether
    its every linearised loop is stable: arrays (n,); +inf for a margin that is infinite."""
    from exojax.control import margins  # noqa: PLC0415  (a linearisation per world: on demand)

    gm, pm, stable = [], [], []
    for t in tasks:
        by_group = margins.of_task(t, gain_set, period, zn_config)
        worst_gm, worst_pm = margins.worst(by_group)
        gm.append(math.inf if worst_gm is None else worst_gm)
        pm.append(math.inf if worst_pm is None else worst_pm)
        stable.append(all(m["stable"] for m in by_group.values()))
    return {
        "gain_margin_db": np.array(gm),
        "phase_margin_deg": np.array(pm),
        "stable": np.array(stable),
    }


def judge(metrics: dict, criteria) -> tuple[np.ndarray, list[list[str]]]:
    """Which worlds pass `criteria` (`[certify]`), and each world's failed criteria by name."""
    n = len(metrics["itae"])
    failed: list[list[str]] = [[] for _ in range(n)]

    def fail(mask, name):
        for i in np.flatnonzero(mask):
            failed[i].append(name)

    if criteria.no_divergence:
        fail(metrics["diverged"], "diverged")
    fail(~(metrics["max_error_deg"] <= criteria.max_error_deg), "max_error")
    fail(~(metrics["saturation"] <= criteria.max_saturation), "saturation")
    if "gain_margin_db" in metrics:
        if criteria.min_gain_margin_db > 0 or criteria.min_phase_margin_deg > 0:
            fail(~metrics["stable"], "unstable")
        if criteria.min_gain_margin_db > 0:
            fail(~(metrics["gain_margin_db"] >= criteria.min_gain_margin_db), "gain_margin")
        if criteria.min_phase_margin_deg > 0:
            fail(~(metrics["phase_margin_deg"] >= criteria.min_phase_margin_deg), "phase_margin")
    return np.array([not f for f in failed], dtype=bool), failed


def check(config: Config, task, backend: str = "mujoco") -> None:
    """Refuse, before any world runs, what certify cannot run on this task on `backend` (as
    `choose_engine` answers it): a range its model gives nothing to act on, worlds of their own
    loop without the native loop or on MJX, MJX's warp implementation without warp-lang.

    Raises:
        ModelError, ScenarioError, ConfigError: one line each
            (`exojax.runs.command.USER_ERRORS`).
    """
    from exojax.engines.batch import ScenarioError  # noqa: PLC0415

    uncertainty.check_model(task.mj_model, config.uncertainty)
    if backend == "mjx":
        if config.uncertainty.varies_loop:
            raise ScenarioError(MJX_ONE_LOOP)
        require_mjx_impl(config.run.mjx_impl)
    else:
        rollout_mujoco.require_world_loops(config.uncertainty.varies_loop)


def choose_engine(config: Config, backend: str, draws: int, steps: int) -> engine_choice.Choice:
    """The engine certify runs on: the one asked for ("mjx", "mujoco"), or for "auto" the one
    predicted to finish `draws` rollouts of `steps` first (`exojax.engines.choice.pick`, one
    call); worlds of their own loop run on the C engine alone, so "auto" takes it for them."""
    if backend == "auto" and config.uncertainty.varies_loop:
        return engine_choice.Choice("mujoco", "the worlds have their own loop: the C engine", {})
    return engine_choice.pick(backend, config.run.mjx_impl, draws, steps, 1)


def certify_seed(config: Config) -> int:
    """The worlds' seed: `[certify] seed`, else the run's (drawn as `CERTIFY`, apart from any
    tune's worlds of the same seed)."""
    return config.run.seed if config.certify.seed < 0 else config.certify.seed


def certify(
    config: Config,
    gain_set,
    draws: int | None = None,
    with_margins: bool = False,
    nthread: int = 0,
    task=None,
    backend: str = "mujoco",
    subjects=(),
    precision: str = "float32",
) -> dict:
    """The certificate of one gain set (a `GainSet`) on `draws` fresh worlds (None:
    `[certify] draws`): the worlds, their metrics, the pass rate and its bound, the worst.

    Args:
        task: the nominal task (a gains file's controller applied); None builds the config's.
        backend: the worlds' engine, "mujoco" (the C engine), "mjx" or "auto"
            (`choose_engine`); the worst worlds' traces are the C engine's whichever it is.
        subjects: `[certify] subjects`' (who, task) pairs (`who` a dict of height, mass and
            period; `task` that subject's nominal task at `task`'s horizon): world i is drawn on
            subjects[i mod N]'s task; empty: every world on `task`.
        precision: MJX's, "float32" or "float64" (`world_metrics_mjx`); the C engine's is
            float64 whatever this says.
    """
    draws = config.certify.draws if draws is None else draws
    seed = certify_seed(config)
    task = build_task(config) if task is None else task
    choice = choose_engine(config, backend, draws, task.steps)
    check(config, task, choice.backend)
    for _, subject_task in subjects:
        check(config, subject_task, choice.backend)
    began = time.perf_counter()
    worlds, tasks = _worlds(config, task, seed, 0, draws, subjects)
    seconds = {"worlds_s": time.perf_counter() - began}
    began = time.perf_counter()
    if choice.backend == "mjx":
        metrics, parts = world_metrics_mjx(
            tasks, gain_set.values, config.run.mjx_impl, precision=precision
        )
        seconds.update(parts)
    else:
        metrics = world_metrics(tasks, gain_set.values, nthread)
    seconds["metrics_s"] = time.perf_counter() - began
    if with_margins:
        metrics.update(world_margins(tasks, gain_set, config.gait.period, config.zn))
    passed, failed = judge(metrics, config.certify)
    k = int(passed.sum())
    # The worst: failures first, then by max error (the criterion a clinician reads first).
    order = sorted(range(draws), key=lambda i: (bool(passed[i]), -metrics["max_error_deg"][i]))
    worst = [
        {
            "world": worlds[i].to_dict(),
            **({"subject": subjects[i % len(subjects)][0]} if subjects else {}),
            "failed": failed[i],
            **{key: _plain(values[i]) for key, values in metrics.items()},
        }
        for i in order[:WORST_LISTED]
    ]
    return {
        "gains": gain_set.to_dict(),
        "draws": draws,
        "seed": seed,
        "purpose": "certify (worlds drawn apart from any tune's)",
        "engine": choice.backend,
        "engine_why": choice.reason,
        "device": engine_choice.device_name(choice.backend),
        **(
            {"mjx_impl": config.run.mjx_impl, "mjx_precision": precision}
            if choice.backend == "mjx"
            else {}
        ),
        "seconds": seconds,
        "steps": int(task.steps),
        "dt": task.dt,
        "uncertainty": dataclasses.asdict(config.uncertainty),
        "criteria": dataclasses.asdict(config.certify) | {"margins_checked": with_margins},
        "passed": k,
        "pass_rate": k / draws,
        "lower_bound_95": risk.clopper_pearson_lower(k, draws, CONFIDENCE),
        "failures_by_criterion": _counts(failed),
        "summary": {key: _summary(values) for key, values in metrics.items()},
        "worst": worst,
        "per_world": {key: [_plain(v) for v in values] for key, values in metrics.items()},
        "per_world_passed": [bool(p) for p in passed],
        "nominal_ranges": uncertainty.nominal(config.uncertainty),
        **({"subjects": [who for who, _ in subjects]} if subjects else {}),
    }


def _worlds(config: Config, task, seed: int, first: int, n: int, subjects=()):
    """(worlds, tasks) of certify's worlds first .. first + n - 1, each drawn by its index alone
    (the same world whoever else is drawn): on `task`, or on subject i mod N's task."""
    u = config.uncertainty
    if not subjects:
        return uncertainty.worlds_of(task, u, seed, uncertainty.CERTIFY, n, first)
    drawn = [
        uncertainty.worlds_of(subjects[i % len(subjects)][1], u, seed, uncertainty.CERTIFY, 1, i)
        for i in range(first, first + n)
    ]
    return [w for (w,), _ in drawn], [t for _, (t,) in drawn]


def worst_traces(
    config: Config, gain_set, certificate: dict, task=None, nthread: int = 0, subjects=()
):
    """The worst worlds of `certificate` re-simulated to traces: {"world" (n,), "t" (T,),
    "qref", "q", "ctrl", "tau" (n, T, 6)}, the worlds redrawn from their indices (a world is
    the same whoever else is drawn), on their subjects' tasks where `subjects` (`certify`'s)."""
    task = build_task(config) if task is None else task
    index = [w["world"]["index"] for w in certificate["worst"]]
    tasks = [_worlds(config, task, certificate["seed"], i, 1, subjects)[1][0] for i in index]
    n = len(tasks)
    gains = np.repeat(np.asarray(gain_set.values, float)[None], n, 0)
    _, rec = rollout_mujoco.record_batch(tasks, np.arange(n), gains, nthread, replay=False)
    return {
        "world": np.array(index),
        "t": task.times,
        "qref": np.stack([t.qref for t in tasks]),
        **{k: rec[k].swapaxes(0, 1) for k in ("q", "ctrl", "tau")},
    }


def _counts(failed) -> dict:
    out: dict = {}
    for names in failed:
        for name in names:
            out[name] = out.get(name, 0) + 1
    return out


def _summary(values) -> dict:
    values = np.asarray(values, float)
    finite = values[np.isfinite(values)]
    if not len(finite):
        return {"finite": 0}
    return {
        "finite": int(len(finite)),
        "median": float(np.median(finite)),
        "p95": float(np.percentile(finite, 95)),
        "max": float(finite.max()),
    }


def _plain(value):
    if isinstance(value, np.bool_ | bool):
        return bool(value)
    return float(value)
