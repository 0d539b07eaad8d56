"""Shared test setup: JAX on the CPU with a persistent compilation cache, and session fixtures.

Compiling the vmapped MJX rollout is most of the suite's cost on a small CPU (about 20 s a
program), so the MJX tests share one task, one device copy and one jitted evaluate, always
called with the same shapes: `MJX_PARTICLES` particles over `CYCLE_STEPS` steps.
"""

from __future__ import annotations

import os
import pathlib

# Before anything imports jax: the tests run on the CPU unless JAX_PLATFORMS says otherwise.
os.environ.setdefault("JAX_PLATFORMS", "cpu")
# Before anything imports numpy: its AVX-512 (x86-64-v4) kernels off, so that numpy's sines and
# exponentials (the margins' frequency responses) round as on a CPU without AVX-512, and the
# recorded results (tests/test_record.py) hold to the bit on either. Measured: with them on, a
# margin differed in its last digits (18.80295798664315 deg against 18.80295798664318).
os.environ.setdefault("NPY_DISABLE_CPU_FEATURES", "X86_V4 AVX512_ICL AVX512_SPR")

import absl.logging  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

REPO = pathlib.Path(__file__).resolve().parent.parent
jax.config.update("jax_compilation_cache_dir", str(REPO / ".jax_cache"))
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
absl.logging.set_verbosity(absl.logging.ERROR)

from exojax.body import model, task  # noqa: E402
from exojax.engines.mjx import rollout as rollout_mjx  # noqa: E402

CYCLE_STEPS = 1000  # one 2 s gait cycle at the model's 2 ms step
MJX_PARTICLES = 4  # the one batch size the shared MJX program is compiled for


@pytest.fixture(scope="session")
def mj_model():
    """The default model (the paper's subject), as written in models/. Do not mutate it."""
    return model.load_model()


@pytest.fixture(scope="session")
def cycle_task(mj_model):
    """One gait cycle (1000 steps of 2 ms) on the default model."""
    return task.make_task(mj_model, steps=CYCLE_STEPS)


@pytest.fixture(scope="session")
def mjx_device(cycle_task):
    return rollout_mjx.put(cycle_task)


@pytest.fixture(scope="session")
def mjx_evaluate(cycle_task, mjx_device):
    """`score(gains (4, 3, 3)) -> ITAE (4, 3)` on the cycle task: the suite's one MJX evaluate."""
    evaluate = rollout_mjx.make_evaluate(cycle_task)

    def score(gains):
        gains = jnp.asarray(gains, dtype=jnp.float32)
        # Another shape would compile a second program: keep the suite to this one.
        assert gains.shape == (MJX_PARTICLES, 3, 3), gains.shape
        return np.asarray(evaluate(mjx_device, gains), dtype=float)

    return score


@pytest.fixture(scope="module")
def zn_once():
    """`zn.run_zn_many` computing each model's Z-N under each setting once for the module (Z-N
    depends on the model and its settings alone), so that a module of many small cohorts pays
    for each subject's searches once (`pytestmark = pytest.mark.usefixtures("zn_once")`). A
    search that fails is not kept: it raises again."""
    from exojax import zn  # noqa: PLC0415

    cache, real = {}, zn.run_zn_many

    def key(mj_model, config):
        return config, mj_model.body_mass.tobytes(), mj_model.body_pos.tobytes()

    def cached(mj_models, config=None, adrs=None, progress=None):
        new = [m for m in mj_models if key(m, config) not in cache]
        for m, result in zip(new, real(new, config), strict=True):
            cache[key(m, config)] = result
        results = [cache[key(m, config)] for m in mj_models]
        for i, result in enumerate(results):
            if progress is not None:
                progress(i + 1, len(results), {"model": i, "result": result})
        return results

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(zn, "run_zn_many", cached)
        yield


@pytest.fixture(scope="session")
def stop_and_resume():
    """`stop_and_resume(config, folder, stop_after=2, zn_result=None)`: the config tuned whole in
    folder/whole, and stopped after `stop_after` iterations in folder/part then resumed there;
    returns (whole result, resumed result, whole history.json, resumed history.json)."""
    import json  # noqa: PLC0415

    from exojax import tuning  # noqa: PLC0415

    def run(config, folder, stop_after=2, zn_result=None):
        whole = tuning.run(config, folder / "whole", zn_result=zn_result)
        part = tuning.run(config, folder / "part", stop_after=stop_after, zn_result=zn_result)
        assert part == {}, "a stopped run returns no result"
        resumed = tuning.run(config, folder / "part", resume=True)
        histories = (
            json.loads((folder / n / "history.json").read_text()) for n in ("whole", "part")
        )
        return (whole, resumed, *histories)

    return run
