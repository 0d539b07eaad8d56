"""What one MJX physics step of the model is made of, as this machine's XLA compiles it.

    python -m exojax.experiments.step_cost [--out FILE] [--impl jax|warp] [--batch B]

A step's time at small batches is set by how many kernels it launches, not by its arithmetic:
this counts the JAX operations in `mjx.step`, the loops among them, and the operations left in
the compiled program outside fusions (each a kernel or library call on a GPU; on a CPU the same
count of separately run pieces). It counts the same in the rollout as the tune compiles it (B
simulations, the PID law and ITAE around each step), where a loop depth of 1 is once a physics
step. With `--impl warp` the physics is one call into Warp's own kernels, which XLA does not see:
what is counted is the XLA work around it. Run it on the GPU to count that GPU's kernels.
"""

from __future__ import annotations

import collections
import json
import pathlib
import re
import sys

from exojax import config as cfg
from exojax.engines import choice as engine_choice
from exojax.experiments.bench.options import impl_argument
from exojax.runs import command
from exojax.runs.args import OneLineParser, check_output_file, positive_int

# Instructions that only rename or bundle buffers: no kernel runs for them.
FREE = {"parameter", "constant", "bitcast", "tuple", "get-tuple-element"}
# A computation starts unindented ("%name (params) -> type {" or "ENTRY %name ..."); its
# instructions are indented; a lone "}" ends it.
_HEADER = re.compile(r"^(?:ENTRY\s+)?%?([\w.\-]+)\s.*\{\s*$")
_COMMENT = re.compile(r"/\*.*?\*/")
_OPCODE = re.compile(r"=\s*(?:\([^=]*?\)|\S+)\s+([a-z][\w-]*)\(")
# The computations an instruction runs as code of its own: loop conditions and bodies, branches,
# plain calls. A fusion's body is one kernel and a reducer's (to_apply of a reduce, sort,
# scatter) runs inside its caller's kernel: neither is followed.
_FOLLOWED = {"while": ("condition", "body"), "conditional": ("branch_computations",)}


def jaxpr_counts(jaxpr) -> collections.Counter:
    """Primitives in a jaxpr, nested jaxprs (loop bodies, branches, inner jits) included."""
    counts = collections.Counter()
    for eqn in jaxpr.eqns:
        counts[eqn.primitive.name] += 1
        for value in eqn.params.values():
            for sub in value if isinstance(value, list | tuple) else [value]:
                inner = getattr(sub, "jaxpr", sub)
                if hasattr(inner, "eqns"):
                    counts += jaxpr_counts(inner)
    return counts


def _computations(text: str) -> tuple[dict[str, list[str]], str]:
    """The module's computations (name -> instruction lines, comments removed) and ENTRY's name."""
    computations: dict[str, list[str]] = {}
    name = entry = None
    for line in text.splitlines():
        header = _HEADER.match(line)
        if header and not line.startswith(" "):
            name = header.group(1)
            computations[name] = []
            if line.startswith("ENTRY"):
                entry = name
        elif name is not None and line.strip() == "}":
            name = None
        elif name is not None:
            computations[name].append(_COMMENT.sub("", line))
    if entry is None:
        raise ValueError("no ENTRY computation in the HLO text")
    return computations, entry


def _callees(line: str, opcode: str) -> list[str]:
    keys = _FOLLOWED.get(opcode, ("to_apply", "calls") if opcode == "call" else ())
    names = []
    for key in keys:
        match = re.search(key + r"=\{?([^}]*?)(?:\}|,\s*[a-z_]+=|$)", line)
        if match:
            names += [n.strip().lstrip("%") for n in match.group(1).split(",") if n.strip()]
    return names


def _walk(text: str):
    """(opcode, loop depth) of each instruction that runs as a kernel (or library call): those
    of ENTRY and of the loop bodies, conditions, branches and calls it reaches, depth counting
    the while loops around it; fusion bodies and reducers count as the one instruction that
    runs them."""
    computations, entry = _computations(text)
    seen, todo = set(), [(entry, 0)]
    while todo:
        name, depth = todo.pop()
        if name in seen or name not in computations:
            continue
        seen.add(name)
        for line in computations[name]:
            match = _OPCODE.search(line)
            if not match:
                continue
            opcode = match.group(1)
            if opcode not in FREE:
                yield opcode, depth
            inner = depth + (opcode == "while")
            todo += [(callee, inner) for callee in _callees(line, opcode)]


def hlo_counts(text: str) -> dict:
    """Instructions that run as kernels in a compiled HLO module, by opcode (see `_walk`)."""
    return dict(collections.Counter(opcode for opcode, _ in _walk(text)))


def hlo_counts_by_loop_depth(text: str) -> dict:
    """The same instructions by how many while loops enclose them: depth 0 runs once a call,
    depth 1 once a trip of its loop, depth 2 once a trip of a loop inside that one."""
    return dict(sorted(collections.Counter(depth for _, depth in _walk(text)).items()))


def traced_step(task, impl: str = "jax"):
    """One `mjx.step` of the task's model as the rollouts run it: (its jaxpr, the text of its
    compiled HLO module)."""
    import jax  # noqa: PLC0415

    from exojax.engines.mjx import rollout as rollout_mjx  # noqa: PLC0415

    device = rollout_mjx.put(task, impl, batch=1)

    def step(model, data):
        with jax.default_matmul_precision(rollout_mjx.MATMUL_PRECISION):
            return rollout_mjx.mjx.step(model, data)

    jaxpr = jax.make_jaxpr(step)(device.mjx_model, device.data0).jaxpr
    return jaxpr, jax.jit(step).lower(device.mjx_model, device.data0).compile().as_text()


def compiled_rollout(task, impl: str, batch: int) -> str:
    """The text of the compiled HLO module of `batch` rollouts, as the tune evaluates them."""
    import jax.numpy as jnp  # noqa: PLC0415

    from exojax.engines.mjx import rollout as rollout_mjx  # noqa: PLC0415

    device = rollout_mjx.put(task, impl, batch=batch)
    gains = jnp.ones((batch, 3, 3), jnp.float32)  # only shapes matter to the compile
    return rollout_mjx.make_evaluate(task).lower(device, gains).compile().as_text()


def _main(argv) -> int:
    p = OneLineParser(prog="python -m exojax.experiments.step_cost")
    p.add_argument("--out", type=pathlib.Path)
    impl_argument(p)
    p.add_argument(
        "--batch", type=positive_int("--batch"), default=31, help="the rollout's simulations"
    )
    args = p.parse_args(argv)
    if args.out is not None:
        check_output_file(args.out)

    task = cfg.build_task(cfg.override(cfg.default_config(), steps=2))
    jaxpr, compiled = traced_step(task, args.impl)
    jaxpr_ops = jaxpr_counts(jaxpr)
    kernels = hlo_counts(compiled)
    by_depth = hlo_counts_by_loop_depth(compiled)
    rollout_by_depth = hlo_counts_by_loop_depth(compiled_rollout(task, args.impl, args.batch))
    report = {
        "device": engine_choice.device_name("mjx"),
        "mjx_impl": args.impl,
        "jax_operations": sum(jaxpr_ops.values()),
        "loops": {k: jaxpr_ops[k] for k in ("while", "scan", "cond")},
        "compiled_operations_outside_fusions": sum(kernels.values()),
        "compiled_by_opcode": dict(sorted(kernels.items(), key=lambda kv: -kv[1])),
        # Depth 1 is the Newton solver's loop (up to opt.iterations trips), depth 2 its line
        # search (a scan: all opt.ls_iterations trips, every solver iteration).
        "compiled_by_loop_depth": by_depth,
        # The rollout of `batch` simulations: depth 0 once a rollout, 1 once a physics step (the
        # scan over time, with the PID law and ITAE), 2 and 3 the step's solver loops as above.
        "rollout_batch": args.batch,
        "rollout_by_loop_depth": rollout_by_depth,
        "solver_caps": {
            "iterations": task.mj_model.opt.iterations,
            "ls_iterations": task.mj_model.opt.ls_iterations,
        },
    }
    loops = report["loops"]
    print(
        f"{report['device']} ({args.impl}): one physics step is {report['jax_operations']} JAX "
        f"operations ({loops['while']} while, {loops['scan']} scan, {loops['cond']} cond), "
        f"compiled into {report['compiled_operations_outside_fusions']} operations that run on "
        f"their own ({kernels.get('fusion', 0)} fusions, {kernels.get('while', 0)} while loops); "
        f"by loop depth {by_depth}; in the rollout of {args.batch}, by loop depth "
        f"{rollout_by_depth}"
    )
    if args.out:
        args.out.write_text(json.dumps(report, indent=2) + "\n")
    return 0


def main(argv=None) -> int:
    return command.run_command(_main, argv, command="exojax step_cost")


if __name__ == "__main__":
    sys.exit(main())
