"""The engines' names: the backends a run may ask for and MJX's kernel implementations."""

BACKENDS = ("auto", "mjx", "mujoco")
# MJX's implementations of the physics: "jax" (XLA's kernels, on any JAX device) and "warp"
# (MuJoCo Warp's own CUDA kernels; needs the optional warp-lang package, and runs on the CPU too).
MJX_IMPLS = ("jax", "warp")
