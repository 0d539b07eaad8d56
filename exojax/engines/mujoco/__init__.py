"""engines/mujoco."""
