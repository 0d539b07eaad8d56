"""Throughput benchmark: MJX against the C engine on the same machine, and the paper-sized tune
(`python -m exojax.experiments.bench`, usage in `exojax.experiments.bench.cli`).

- `measure`: the gain sets timed and the timers (median, interleaved);
- `throughput`: the rows of MJX and the C engine per batch, with the open-loop physics floor;
- `tune`: the paper-sized tune's wall time per engine;
- `cohort`: patients x particles in one engine call, own models against one shared;
- `figure`: throughput.png;
- `options`: `--impl` and `--option`, shared with `exojax.experiments.parity` and `step_cost`;
- `cli`: the command line, results.json and the crossover.
"""

from exojax.experiments.bench.cli import main, parser
from exojax.experiments.bench.cohort import (
    COHORT_PARTICLES,
    COHORT_PATIENTS,
    bench_cohort,
    cohort_engines,
    cohort_tasks,
    run_cohort,
)
from exojax.experiments.bench.figure import plot
from exojax.experiments.bench.measure import interleaved_medians, median_time, particle_gains
from exojax.experiments.bench.options import (
    SOLVER_OPTIONS,
    impl_argument,
    mjx_impl,
    option_argument,
    set_options,
    solver_option,
)
from exojax.experiments.bench.throughput import (
    CPU_ONLY_BATCHES,
    GPU_BATCHES,
    bench_mjx,
    bench_mujoco,
    open_loop_controls,
    open_loop_rollout,
)
from exojax.experiments.bench.tune import PAPER, bench_tune

__all__ = [
    "COHORT_PARTICLES",
    "COHORT_PATIENTS",
    "CPU_ONLY_BATCHES",
    "GPU_BATCHES",
    "PAPER",
    "SOLVER_OPTIONS",
    "bench_cohort",
    "bench_mjx",
    "bench_mujoco",
    "bench_tune",
    "cohort_engines",
    "cohort_tasks",
    "impl_argument",
    "interleaved_medians",
    "main",
    "median_time",
    "mjx_impl",
    "open_loop_controls",
    "open_loop_rollout",
    "option_argument",
    "parser",
    "particle_gains",
    "plot",
    "run_cohort",
    "set_options",
    "solver_option",
]
