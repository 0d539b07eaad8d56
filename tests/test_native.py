"""Tests of the native C-engine loop (exojax.native): parity with the NumPy loop it replaces,
+inf for divergence, exact replay of its traces, the Z-N loop, and the fallback where it cannot
load. The NumPy loop (`native_loop=False`) is the reference implementation."""

import dataclasses
import pathlib
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from exojax import zn
from exojax.body import model, task
from exojax.core import pid
from exojax.engines.mujoco import native
from exojax.engines.mujoco import rollout as rollout_mujoco
from exojax.experiments.bench import particle_gains

pytestmark = pytest.mark.skipif(not native.available(), reason="the native loop does not load")

REPO = pathlib.Path(__file__).resolve().parents[1]
BASE = np.array([[600.0, 300.0, 30.0], [400.0, 200.0, 20.0], [150.0, 60.0, 5.0]])
UNSTABLE = np.tile([-2000.0, 0.0, 0.0], (3, 1))  # positive feedback at full torque


def _replay(mj_model, trace, adr):
    """q (T, 6) of a fresh MjData stepped from the trace's initial state with its ctrl."""
    mj_data = mujoco.MjData(mj_model)
    mj_data.qpos[:], mj_data.qvel[:] = trace["qpos0"], trace["qvel0"]
    q = np.zeros_like(trace["q"])
    for k, u in enumerate(trace["ctrl"]):
        q[k] = mj_data.qpos[adr.qpos]
        mj_data.ctrl[adr.actuator] = u
        mujoco.mj_step(mj_model, mj_data)
    return q


def test_compile_spec_reserves_userdata_for_the_native_loop():
    """Every model exojax compiles, the default and a rebuilt one, has room for the loop."""
    rebuilt = model.compile_spec(model.build_spec())
    for mj_model in (model.load_model(), rebuilt):
        assert mj_model.nuserdata >= native.USERDATA_SIZE and native.supports(mj_model)


def test_struct_offsets_point_at_the_arrays(mj_model):
    """The offsets found on the probe models hold the exo model's qpos, ctrl, userdata pointers."""
    mj_data = mujoco.MjData(mj_model)
    offsets = native.mjdata_offsets()
    words = np.ctypeslib.as_array(
        (np.ctypeslib.ctypes.c_uint64 * (max(offsets.values()) // 8 + 1)).from_address(
            mj_data._address
        )
    )
    for name, offset in offsets.items():
        assert int(words[offset // 8]) == getattr(mj_data, name).ctypes.data, name


def test_native_itae_equals_the_numpy_loop_over_the_full_horizon_with_contact(mj_model):
    """On the paper's model over 4000 steps with contact, 30 gain sets (tracking, saturated,
    diverging) score the same on both loops to 1e-9 relative, +inf on the same ones."""
    full = task.make_task(mj_model)
    assert full.steps == 4000
    gains = np.concatenate(
        [
            particle_gains(24, seed=3),
            [20.0 * BASE, 50.0 * BASE],  # saturated most of the time
            [UNSTABLE, np.full((3, 3), np.nan), 5.0 * UNSTABLE],
            [np.where(np.arange(3)[:, None] == 1, UNSTABLE, BASE)],  # only the knees unstable
        ]
    )
    assert gains.shape == (30, 3, 3)
    numpy_itae = rollout_mujoco.evaluate(full, gains, native_loop=False)
    native_itae = rollout_mujoco.evaluate(full, gains, native_loop=True)
    finite = np.isfinite(numpy_itae)
    np.testing.assert_array_equal(np.isfinite(native_itae), finite)
    assert finite[:26].all() and not finite[26:].any()
    np.testing.assert_allclose(native_itae[finite], numpy_itae[finite], rtol=1e-9, atol=0)
    loop = rollout_mujoco.native_loop_of(full)
    gains6 = pid.per_actuator(gains[:1])
    one = native.run(mj_model, loop, gains6, full.qpos0, full.qvel0, 4000, record=("ncon",))
    assert (one.records["ncon"] > 0).sum() > 400, "the feet should be on the floor"
    saturated = rollout_mujoco.traces(task.make_task(mj_model, steps=300), 20.0 * BASE)
    assert (np.abs(saturated["ctrl"]) == full.adr.torque_limit).any(axis=0).all()


def test_unstable_gain_scores_inf_on_the_native_path_and_spares_the_others(cycle_task):
    """A deliberately unstable particle scores +inf; its batch mates score as they do alone."""
    gains = np.stack([BASE, UNSTABLE, 0.7 * BASE])
    together = rollout_mujoco.evaluate(cycle_task, gains, native_loop=True)
    assert np.isposinf(together[1]).all() and np.isfinite(together[[0, 2]]).all()
    alone = rollout_mujoco.evaluate(cycle_task, gains[[0, 2]], native_loop=True)
    np.testing.assert_array_equal(together[[0, 2]], alone)


def test_warning_counters_rising_score_inf_on_both_loops(cycle_task, tmp_path, monkeypatch):
    """A simulation whose MuJoCo warnings rise (here from an infinite initial velocity) scores
    +inf on the native and the NumPy loop alike."""
    monkeypatch.chdir(tmp_path)  # the NumPy loop's warning goes to MUJOCO_LOG.TXT there
    qvel0 = cycle_task.qvel0.copy()
    qvel0[0] = np.inf
    warned = dataclasses.replace(task.make_task(cycle_task.mj_model, steps=20), qvel0=qvel0)
    for native_loop in (True, False):
        itae = rollout_mujoco.evaluate(warned, np.stack([BASE, BASE]), native_loop=native_loop)
        assert np.isposinf(itae).all(), native_loop


def test_native_traces_replay_bit_for_bit_and_equal_the_numpy_loops(cycle_task):
    """Native traces equal the NumPy loop's exactly, and replaying their ctrl reproduces q."""
    native_trace = rollout_mujoco.traces(cycle_task, BASE, native_loop=True)
    numpy_trace = rollout_mujoco.traces(cycle_task, BASE, native_loop=False)
    for key in ("q", "ctrl", "tau", "itae"):
        np.testing.assert_array_equal(native_trace[key], numpy_trace[key], err_msg=key)
    q = _replay(cycle_task.mj_model, native_trace, cycle_task.adr)
    np.testing.assert_array_equal(q, native_trace["q"])


def test_per_joint_gains_k6_agree_with_the_numpy_loop(cycle_task):
    """Gains per joint (K = 6), left and right apart, score alike on both loops."""
    gains = np.concatenate([BASE, 1.3 * BASE])[None] * np.array([[1.0], [0.8]])[:, :, None]
    np.testing.assert_array_equal(
        rollout_mujoco.evaluate(cycle_task, gains, native_loop=True),
        rollout_mujoco.evaluate(cycle_task, gains, native_loop=False),
    )


def test_callbacks_are_restored_after_the_call(cycle_task):
    """The process-global control callback and warning handler are back as they were."""
    before = mujoco.get_mjcb_control(), mujoco.get_mju_user_warning()
    rollout_mujoco.evaluate(task.make_task(cycle_task.mj_model, steps=5), BASE[None])
    assert (mujoco.get_mjcb_control(), mujoco.get_mju_user_warning()) == before


def test_a_model_without_room_runs_the_numpy_loop_and_refuses_a_forced_native_one(mj_model):
    """A model not compiled through compile_spec has no userdata: the NumPy loop scores it."""
    bare = mujoco.MjModel.from_xml_path(str(model.MODEL_PATH))
    assert bare.nuserdata == 0
    short = task.make_task(bare, steps=50)
    np.testing.assert_array_equal(
        rollout_mujoco.evaluate(short, BASE[None]),
        rollout_mujoco.evaluate(task.make_task(mj_model, steps=50), BASE[None], native_loop=True),
    )
    with pytest.raises(ValueError, match="compile_spec"):
        rollout_mujoco.evaluate(short, BASE[None], native_loop=True)


def test_zn_native_traces_equal_the_python_loops(mj_model, monkeypatch):
    """The Z-N P loop's traces are the same on the native and the Python loop, rungs that
    oscillate and saturate included."""
    config = dataclasses.replace(zn.default_zn_config(), duration=0.6)
    kps = np.array([15.0, 150.0, 600.0, 20000.0])
    simulates = [zn.make_p_loop(mj_model, kind, config) for kind in ("knee", "ankle")]
    native_traces = [simulate(kps) for simulate in simulates]
    monkeypatch.setattr(native, "available", lambda: False)
    for simulate, traces in zip(simulates, native_traces, strict=True):
        np.testing.assert_array_equal(traces, simulate(kps))
        assert traces.shape == (4, 2, 300) and np.isfinite(traces).all()


def test_without_numba_one_line_on_stderr_and_the_numpy_loop_runs():
    """With numba unimportable, the first evaluate says so in one stderr line, once, and the
    NumPy loop scores as it would have."""
    script = (
        "import sys; sys.modules['numba'] = None\n"
        "import numpy as np\n"
        "from exojax.body import model, task\n"
        "from exojax.engines.mujoco import native\n"
        "from exojax.engines.mujoco import rollout as rollout_mujoco\n"
        "t = task.make_task(model.load_model(), steps=30)\n"
        f"g = np.array({BASE.tolist()})[None]\n"
        "a = rollout_mujoco.evaluate(t, g); b = rollout_mujoco.evaluate(t, g)\n"
        "assert not native.available()\n"
        "c = rollout_mujoco.evaluate(t, g, native_loop=False)\n"
        "print(bool((a == b).all() and (a == c).all()))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=120, cwd=REPO
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "True"
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "native C-engine loop is unavailable" in lines[0], lines


def test_a_kept_batch_scores_as_a_fresh_one_whatever_ran_before(cycle_task):
    """The batch native.run keeps between calls is reset to new: after a diverging call, the same
    gains score bit for bit as in a batch made for them (the NumPy loop makes one each call)."""
    gains = particle_gains(4, seed=1)
    unstable = np.full_like(gains, 1e6)
    first = rollout_mujoco.evaluate(cycle_task, gains)
    rollout_mujoco.evaluate(cycle_task, unstable)
    again = rollout_mujoco.evaluate(cycle_task, gains)
    fresh = rollout_mujoco.evaluate(cycle_task, gains, native_loop=False)
    np.testing.assert_array_equal(first, again)
    np.testing.assert_array_equal(again, fresh)


def test_each_simulation_ends_at_its_own_steps_as_its_own_call_would(mj_model):
    """With steps per simulation, each one's ITAE, divergence and records up to its length are
    its own call's, and its records past it repeat its last: a P loop that crosses the error
    limit after the shorter length diverges in the longer call only."""
    config = zn.default_zn_config()
    loops = [
        zn.joint_loop(mj_model, zn.plan(mj_model, kind, config).rig, config.step, 0.5)
        for kind in ("knee", "ankle")
    ]
    tables = [loop.native_loop()._replace(max_error=1.5 * config.step) for loop in loops]
    # Above the knee's Ku: the oscillation grows through the error limit at step `cross`.
    unstable = loops[0].gains(np.array([600.0]))
    free = native.run(
        loops[0].mj_model, tables[0]._replace(max_error=np.inf), unstable, loops[0].qpos0,
        np.zeros(mj_model.nv), 300, record=("qpos",),
    )  # fmt: skip
    error = np.abs(loops[0].qref - free.records["qpos"][0][:, loops[0].qadr]).max(axis=-1)
    cross = int(np.argmax(error > tables[0].max_error)) + 1  # the step that measures it
    assert 20 < cross < 280, cross
    gains = np.concatenate([unstable, unstable, loops[1].gains(np.array([5.0, 40.0]))])
    steps = np.array([cross - 10, cross + 10, cross + 10, 7])
    scenario = np.array([0, 0, 1, 1])
    args = ([loop.mj_model for loop in loops], tables, gains)
    starts = (np.stack([loop.qpos0 for loop in loops]), np.zeros((2, mj_model.nv)))
    together = native.run(*args, *starts, steps, record=("qpos",), scenario=scenario)
    assert together.diverged.tolist() == [False, True, False, False]
    for i, (s, n) in enumerate(zip(scenario, steps, strict=True)):
        alone = native.run(
            loops[s].mj_model, tables[s], gains[i : i + 1], loops[s].qpos0,
            np.zeros(mj_model.nv), n, record=("qpos",),
        )  # fmt: skip
        np.testing.assert_array_equal(together.itae[i], alone.itae[0])
        assert together.diverged[i] == alone.diverged[0]
        q = together.records["qpos"][i]
        np.testing.assert_array_equal(q[:n], alone.records["qpos"][0])
        np.testing.assert_array_equal(q[n:], np.broadcast_to(q[n - 1], q[n:].shape))
