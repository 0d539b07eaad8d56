"""exojax: PID tuning of a lower-limb exoskeleton by Ziegler-Nichols and an adaptive particle swarm.

The swarm scores every particle's gains on the multibody model itself, with MuJoCo MJX on an
accelerator and the MuJoCo C engine as its twin on CPUs.

For notebooks (see `exojax.api`)::

    result = exojax.tune("experiments/quick.toml")
    metrics = exojax.evaluate(result, "experiments/quick.toml")

`import exojax` stays light: jax and MuJoCo load only when a tune or an evaluation runs. The
driver and the evaluation themselves are `exojax.tuning` and `exojax.evaluation`; the house's
layers are listed in `exojax.layers`.
"""

import importlib

from exojax.core.joints import GAIN_NAMES, JOINT_KINDS, JOINT_NAMES

__version__ = "0.1.0"

__all__ = ["GAIN_NAMES", "JOINT_KINDS", "JOINT_NAMES", "GainSet", "Metrics", "Result"]
__all__ += ["evaluate", "tune"]

# Names a notebook reaches from the package, and the module each is imported from on first use.
_LAZY = {
    "tune": "exojax.api",
    "evaluate": "exojax.api",
    "Result": "exojax.api",
    "Metrics": "exojax.api",
    "GainSet": "exojax.core.gainset",
}


def __getattr__(name: str):
    if name not in _LAZY:
        raise AttributeError(f"module 'exojax' has no attribute {name!r}")
    return getattr(importlib.import_module(_LAZY[name]), name)


def __dir__():
    return sorted([*globals(), *_LAZY])
