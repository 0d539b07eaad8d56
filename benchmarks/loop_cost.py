"""What the loop around the law (`[loop]`, exojax.control_loop) costs, and whether MJX still agrees
with the C engine in it.

    python benchmarks/loop_cost.py [--particles N] [--steps T] [--out FILE]

For one gait cycle on the default model, N particles around the test suite's gains: MJX's
throughput (physics steps per second, the median of three calls after compiling) on the ideal
loop and on a loop with every part on (a controller at half the physics rate, one period of
delay, a 14-bit encoder, seeded noise, a torque-rate limit); and on both MJX's ITAE against the
C engine's on the same noise (max relative difference over the particles neither engine saw
diverge). Prints one JSON object (also written to --out).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import time

import jax
import jax.numpy as jnp
import numpy as np

from exojax.body import model, task
from exojax.core import loop as control_loop
from exojax.engines.mjx import rollout as rollout_mjx
from exojax.engines.mujoco import rollout as rollout_mujoco
from exojax.experiments.bench import median_time, particle_gains

ROBOT = control_loop.LoopConfig(
    control_every=2,
    delay_periods=1,
    encoder_counts=2**14,
    noise_std=2e-4,
    noise_seed=3,
    torque_rate_limit=2000.0,
)


def measure(particles: int, steps: int) -> dict:
    mj_model = model.load_model()
    gains = particle_gains(particles)
    out = {"device": str(jax.devices()[0]), "particles": particles, "steps": steps}
    for name, loop in (("ideal", control_loop.LoopConfig()), ("robot", ROBOT)):
        the_task = task.make_task(mj_model, steps=steps, loop=loop)
        device = rollout_mjx.put(the_task)
        evaluate = rollout_mjx.make_evaluate(the_task)
        g = jnp.asarray(gains, jnp.float32)
        start = time.perf_counter()
        mjx_itae = np.asarray(evaluate(device, g).block_until_ready(), float)
        out[f"mjx_{name}_compile_s"] = time.perf_counter() - start
        wall = median_time(lambda d=device, e=evaluate, g=g: e(d, g).block_until_ready(), 3)
        out[f"mjx_{name}_steps_per_s"] = particles * steps / wall
        c_itae = rollout_mujoco.evaluate(the_task, gains)
        finite = np.isfinite(c_itae).all(axis=1) & np.isfinite(mjx_itae).all(axis=1)
        rel = np.abs(mjx_itae[finite] / c_itae[finite] - 1)
        out[f"{name}_mjx_vs_c_max_rel"] = float(rel.max()) if rel.size else None
        out[f"{name}_finite_particles"] = int(finite.sum())
    return out


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--particles", type=int, default=1024)
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--out", type=pathlib.Path)
    args = parser.parse_args(argv)
    result = measure(args.particles, args.steps)
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
