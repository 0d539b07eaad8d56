"""`--backend auto`: the engine predicted to finish first, from measured throughput."""

import json
import math
import pathlib

import numpy as np
import pytest

from exojax.engines import choice as ec

ROOT = pathlib.Path(__file__).resolve().parents[1]

# A made-up accelerator: MJX latency-bound at 1 ms a step up to 1024 simulations, then flat at
# 2e6 steps/s; a C-engine thread runs 1e5 steps/s, no fixed cost per step; 16 threads; 20 s
# compile.
ENTRY = {
    "mjx": [[32, 32_000.0], [1024, 1_024_000.0], [4096, 2_000_000.0], [16384, 2_000_000.0]],
    "mjx_compile_s": 20.0,
    "mujoco_thread_steps_per_s": 1e5,
    "mujoco_step_overhead_s": 0.0,
    "threads": 16,
}


def test_interpolation_is_exact_at_measured_batches_and_log_linear_between():
    for batch, rate in ENTRY["mjx"]:
        assert ec.mjx_steps_per_s(ENTRY["mjx"], batch) == pytest.approx(rate)
    # Halfway in log batch between 1024 and 4096 is the geometric mean of the rates.
    assert ec.mjx_steps_per_s(ENTRY["mjx"], 2048) == pytest.approx(math.sqrt(1.024e6 * 2e6))
    # Below the smallest batch the time per step stays; above the largest the rate stays.
    assert ec.mjx_steps_per_s(ENTRY["mjx"], 8) == pytest.approx(8_000.0)
    assert ec.mjx_steps_per_s(ENTRY["mjx"], 1 << 20) == pytest.approx(2e6)


def test_prediction_counts_rounds_of_threads_and_one_compile():
    p = ec.predict(ENTRY, batch=31, steps=4000, calls=150, threads=16)
    # 31 simulations on 16 threads: 2 rounds of 4000 steps at 1e5 steps/s, 150 times.
    assert p["mujoco"] == pytest.approx(150 * 2 * 4000 / 1e5)
    # A fixed 50 us a step (NumPy's PID law, the threads' hand-over) adds 0.2 s a call.
    slow = ec.predict(dict(ENTRY, mujoco_step_overhead_s=5e-5), 31, 4000, 150, 16)
    assert slow["mujoco"] == pytest.approx(p["mujoco"] + 150 * 4000 * 5e-5)
    # MJX at 31 (below 32): 1 ms a step, so 4 s a call, plus the compile once.
    assert p["mjx"] == pytest.approx(20.0 + 150 * 4.0)


def test_choice_follows_the_batch_and_the_compile():
    table = {"gpu:Card": ENTRY}
    small = ec.choose(table, "gpu:Card", batch=31, steps=4000, calls=150, threads=16)
    large = ec.choose(table, "gpu:Card", batch=4096, steps=4000, calls=150, threads=16)
    assert (small.backend, large.backend) == ("mujoco", "mjx")
    assert "predicted 12 s on mujoco" in small.reason and "on 16 threads" in small.reason
    # 4096 on 16 threads is 256 rounds, 10.2 s a call on the C engine, 8.2 s on MJX: over 150
    # calls MJX wins, but a single call does not pay back its 20 s compile.
    assert ec.choose(table, "gpu:Card", 4096, 4000, 1, 16).backend == "mujoco"
    no_compile = {"gpu:Card": dict(ENTRY, mjx_compile_s=0.0)}
    assert ec.choose(no_compile, "gpu:Card", 4096, 4000, 1, 16).backend == "mjx"


def test_no_accelerator_or_no_figures():
    assert ec.choose({"gpu:Card": ENTRY}, None, 4096, 4000, 150, 16).backend == "mujoco"
    none = ec.choose({}, "gpu:Card", 31, 4000, 150, 16)
    assert none.backend == "mjx" and "no throughput figures" in none.reason
    other = ec.choose({"gpu:Card": ENTRY}, "gpu:Other", 31, 4000, 150, 16)
    assert other.backend == "mujoco" and "figures of gpu:Card" in other.reason


def test_crossover_is_where_mjx_first_runs_more_steps():
    b = ec.crossover(ENTRY, threads=16)
    rate = ENTRY["mujoco_thread_steps_per_s"]

    def cpu(n):
        return n / math.ceil(n / 16) * rate

    assert ec.mjx_steps_per_s(ENTRY["mjx"], b) > cpu(b)
    assert all(ec.mjx_steps_per_s(ENTRY["mjx"], n) <= cpu(n) for n in range(1, b))
    # 1 ms a step below 1024 simulations: MJX passes 16 threads' 1.6e6 steps/s only above it.
    assert 1024 < b < 4096


def _results(rows, cpu_count=16):
    return {"date": "d", "command": "c", "host": {"cpu_count": cpu_count}, "rows": rows}


def test_condense_recovers_the_thread_rate_and_the_step_overhead():
    rate, overhead, threads, steps = 9e4, 7e-5, 16, 4000
    cpu = [
        {
            "backend": "mujoco",
            "batch": n,
            "steps": steps,
            "wall_s": steps * (overhead + math.ceil(n / threads) / rate),
        }
        for n in (30, 91, 256, 4096)
    ]
    mjx = [
        {
            "backend": "mjx",
            "batch": n,
            "steps": steps,
            "steps_per_s": 1e3 * n,
            "wall_s": 4.0,
            "first_call_s": 4.0 + c,
        }
        for n, c in ((256, 30.0), (30, 25.0))
    ]
    entry = ec.condense(_results(cpu + mjx))
    assert entry["mujoco_thread_steps_per_s"] == pytest.approx(rate)
    assert entry["mujoco_step_overhead_s"] == pytest.approx(overhead)
    assert entry["mjx"] == [[30, 3e4], [256, 2.56e5]]
    assert entry["mjx_compile_s"] == pytest.approx(30.0)
    # One C-engine row cannot separate the two: all of it is taken as the rounds' rate.
    one = ec.condense(_results(cpu[-1:] + mjx))
    assert one["mujoco_step_overhead_s"] == 0.0
    with pytest.raises(ValueError, match="no MJX rows"):
        ec.condense(_results(cpu))


@pytest.mark.parametrize("seed", range(40))
def test_condense_fits_a_positive_rate_from_any_rows(seed):
    """Random rows, one or several, often of one batch size (the rounds then do not differ):
    the rate is positive, the overhead not negative, and noise-free rows are fitted exactly."""
    rng = np.random.default_rng(seed)
    threads = int(rng.choice([2, 16, 128]))
    rate, overhead = rng.uniform(2e4, 2e5), rng.uniform(0.0, 2e-4)
    batches = [int(b) for b in rng.choice([1, 30, 91, 256, 4096], size=rng.integers(1, 5))]
    cpu = [
        {
            "backend": "mujoco",
            "batch": n,
            "steps": 4000,
            "wall_s": 4000 * (overhead + math.ceil(n / threads) / rate),
        }
        for n in batches
    ]
    mjx = [
        {
            "backend": "mjx",
            "batch": 30,
            "steps": 4000,
            "steps_per_s": 3e4,
            "wall_s": 4.0,
            "first_call_s": 20.0,
        }
    ]
    entry = ec.condense(_results(cpu + mjx, cpu_count=threads))
    assert entry["mujoco_thread_steps_per_s"] > 0 and entry["mujoco_step_overhead_s"] >= 0
    for row in cpu:
        predicted = row["steps"] * ec.mujoco_seconds_per_step(entry, row["batch"], threads)
        assert predicted == pytest.approx(row["wall_s"], rel=1e-6)


def test_condense_refuses_rows_that_do_not_grow():
    cpu = [
        {"backend": "mujoco", "batch": n, "steps": 100, "wall_s": w}
        for n, w in ((30, 2.0), (4096, 1.0))
    ]
    mjx = [
        {
            "backend": "mjx",
            "batch": 30,
            "steps": 100,
            "steps_per_s": 1e3,
            "wall_s": 1.0,
            "first_call_s": 2.0,
        }
    ]
    with pytest.raises(ValueError, match="do not grow"):
        ec.condense(_results(cpu + mjx))


# The GPU runs `auto` chooses by: the headline run, and the H200's with MJX's JAX implementation.
# (the GPU run, the later C-engine run of the same host kind or None): the C engine's figures
# were retaken once its loop went native.
TABLE_SOURCES = (
    ("benchmarks/results.json", "benchmarks/h100-2026-12-16/native.json"),
    ("benchmarks/h200-2026-12-15/results.json", "benchmarks/h200-2026-12-16/native.json"),
)


def test_packaged_table_is_the_benchmark_condensed():
    """exojax/engines/throughput.json is the kept GPU runs condensed, one entry each, so they cannot
    drift apart."""
    table = json.loads((ROOT / "exojax" / "engines" / "throughput.json").read_text())
    expected = {}
    for source, c_source in TABLE_SOURCES:
        measured = json.loads((ROOT / source).read_text())
        c_engine = json.loads((ROOT / c_source).read_text()) if c_source else None
        key = ec.table_key(measured["card"], measured.get("mjx_impl", "jax"))
        expected[key] = ec.entry(measured, c_engine)
    assert table == expected
