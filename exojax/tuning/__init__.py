"""Tuning: one loop iterates R runs together (`exojax.tuning.loop`); a tune is that loop's one
run in a run directory, seeded from Z-N (`exojax.tuning.tune`): `tuning.run` and `tuning.prepare`.
"""

from exojax.tuning.tune import prepare, run

__all__ = ["prepare", "run"]
