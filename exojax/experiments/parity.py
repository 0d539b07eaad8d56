"""MJX against the C engine on this machine's JAX device: ITAE per particle and joint.

    python -m exojax.experiments.parity [--steps 1000] [--particles 8] [--out FILE]
                                        [--option NAME=VALUE ...] [--impl jax|warp]

The C engine runs in float64, MJX in float32 (dot products at MATMUL_PRECISION). Prints the largest
relative ITAE difference and writes the figures as JSON when --out is given. `--option` sets
solver options on both engines' model first (as `bench --option` does), to check a speed
variant's parity.
"""

from __future__ import annotations

import json
import pathlib
import sys

import numpy as np

from exojax import config as cfg
from exojax.engines import choice as engine_choice
from exojax.engines.mujoco import rollout as rollout_mujoco
from exojax.experiments.bench.measure import particle_gains
from exojax.experiments.bench.options import impl_argument, option_argument, set_options
from exojax.runs import command
from exojax.runs.args import OneLineParser, check_output_file, int_at_least, positive_int


def _main(argv) -> int:
    p = OneLineParser(prog="python -m exojax.experiments.parity")
    p.add_argument(
        "--steps", type=int_at_least("--steps", 2), default=1000, help="1000 = one gait cycle"
    )
    p.add_argument("--particles", type=positive_int("--particles"), default=8)
    p.add_argument("--out", type=pathlib.Path)
    impl_argument(p)
    option_argument(p)
    args = p.parse_args(argv)
    if args.out is not None:
        check_output_file(args.out)

    from exojax.engines.mjx import rollout as rollout_mjx  # noqa: PLC0415

    task = cfg.build_task(cfg.override(cfg.default_config(), steps=args.steps))
    options = set_options(task.mj_model.opt, args.option)
    gains = particle_gains(args.particles, seed=1)
    c_engine = rollout_mujoco.evaluate(task, gains)
    device = rollout_mjx.put(task, args.impl, batch=args.particles)
    mjx = rollout_mjx.evaluate(task, gains.astype(np.float32), device)
    rel = np.abs(mjx - c_engine) / np.abs(c_engine)
    report = {
        "device": engine_choice.device_name("mjx"),
        "steps": task.steps,
        "particles": args.particles,
        "options": options,
        "mjx_impl": args.impl,
        "max_relative_itae_difference": float(rel.max()),
        "per_joint_max": rel.max(axis=0).tolist(),
        "itae_c_engine": c_engine.tolist(),
        "itae_mjx": mjx.tolist(),
    }
    print(
        f"{report['device']}: max relative ITAE difference {rel.max():.2e} over "
        f"{args.particles} particles x {task.steps} steps"
    )
    if args.out:
        args.out.write_text(json.dumps(report, indent=2) + "\n")
    return 0


def main(argv=None) -> int:
    return command.run_command(_main, argv, command="exojax parity")


if __name__ == "__main__":
    sys.exit(main())
