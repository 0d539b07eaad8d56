"""`python -m exojax certify`: one gain set scored on N worlds it was never tuned on, each drawn
from `[uncertainty]`'s ranges, against `[certify]`'s criteria, with the pass rate's one-sided
95 % lower bound (`exojax.certify.score`; the files: `exojax.certify.report`)."""

from exojax.certify.score import (  # noqa: F401
    MJX_FLOAT64_ONLY_JAX,
    MJX_PRECISIONS,
    certify,
    certify_seed,
    check,
    choose_engine,
    judge,
    world_metrics,
    world_metrics_mjx,
    worst_traces,
)
