"""Ziegler-Nichols stage: the ultimate gain and period of each joint kind's P loop.

Ziegler, J. G. and Nichols, N. B. (1942), "Optimum settings for automatic controllers",
Trans. ASME 64, 759-768: raise the proportional gain of a P loop until it oscillates without
decaying; that gain is Ku, the period Tu, and a table turns them into PID gains.

- `exojax.zn.analysis`: whether an oscillation decays (`analyse`), the search for Ku and Tu as
  a generator (`gain_search`) and its driver through one `simulate` (`ultimate_gain`), the
  table (`zn_gains`, `zn_array`).
- `exojax.zn.planning`: each joint kind's test (`ZNTest`) derived from the model at hand (`plan`,
  `plans`, `make_p_loop`).
- `exojax.zn.search`: every joint kind's result for a cohort in lockstep (`run_zn_many`), and
  for one model (`run_zn`, its call with one model).

The test rig, its simulation and the settings (`ZNConfig`, `ZNError`) live in
`exojax.control.rig`, below this layer, and are re-exported here under their old names.
"""

from exojax.control.rig import (
    JointLoop,
    Rig,
    Simulate,
    ZNConfig,
    ZNError,
    actuator_lag,
    default_zn_config,
    holding_pd,
    joint_inertia,
    joint_loop,
    loop_model,
    loop_simulate,
    make_joint_loop,
    make_rig,
    zn_pose,
)
from exojax.zn.analysis import (
    Oscillation,
    Search,
    analyse,
    gain_search,
    ultimate_gain,
    zn_array,
    zn_gains,
)
from exojax.zn.planning import ZNTest, make_p_loop, plan, plans
from exojax.zn.search import CALL_SIMULATIONS, run_zn, run_zn_many

__all__ = [
    "CALL_SIMULATIONS",
    "JointLoop",
    "Oscillation",
    "Rig",
    "Search",
    "Simulate",
    "ZNConfig",
    "ZNError",
    "ZNTest",
    "actuator_lag",
    "analyse",
    "default_zn_config",
    "gain_search",
    "holding_pd",
    "joint_inertia",
    "joint_loop",
    "loop_model",
    "loop_simulate",
    "make_joint_loop",
    "make_p_loop",
    "make_rig",
    "plan",
    "plans",
    "run_zn",
    "run_zn_many",
    "ultimate_gain",
    "zn_array",
    "zn_gains",
    "zn_pose",
]
