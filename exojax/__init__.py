"""exojax: PID tuning of a lower-limb exoskeleton by Ziegler-Nichols and an adaptive particle swarm.

The swarm scores every particle's gains on the multibody model itself, with MuJoCo MJX on an
accelerator and the MuJoCo C engine as its twin on CPUs.

For notebooks (see `exojax.api`)::

    result = exojax.tune("experiments/quick.toml")
    metrics = exojax.evaluate(result, "experiments/quick.toml")

`import exojax` stays light: jax and MuJoCo load only when a tune or an evaluation runs.
`exojax.tune` and `exojax.evaluate` are the driver's and the evaluation's modules, made callable
(`exojax.tune(config, out=None)` is `exojax.api.tune`), so that `from exojax import tune` still
names the module that `tune.run` lives in.
"""

import importlib

__version__ = "0.1.0"

JOINT_KINDS = ("hip", "knee", "ankle")
JOINT_NAMES = ("hip_l", "knee_l", "ankle_l", "hip_r", "knee_r", "ankle_r")
GAIN_NAMES = ("kp", "ki", "kd")

# Names a notebook reaches from the package, and the module each is imported from on first use.
_LAZY = {
    "tune": "exojax.tune",
    "evaluate": "exojax.evaluate",
    "Result": "exojax.api",
    "Metrics": "exojax.api",
    "GainSet": "exojax.gainset",
}


def __getattr__(name: str):
    if name not in _LAZY:
        raise AttributeError(f"module 'exojax' has no attribute {name!r}")
    module = importlib.import_module(_LAZY[name])
    return module if module.__name__ == f"exojax.{name}" else getattr(module, name)


def __dir__():
    return sorted([*globals(), *_LAZY])
