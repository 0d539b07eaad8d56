"""The loop around the PID law as a robot runs it: `[loop]` in an experiment file.

A robot's controller does not see the true joint angle at every physics step and act at once:
- it runs at its own rate, a whole multiple `control_every` of the physics step, and its
  command is held (zero-order hold) between updates;
- the command it computes at update n reaches the motor at update n + `delay_periods`
  (bus, driver and computation together: transport delay of whole control periods);
- it reads the angle from an encoder of `encoder_counts` counts per revolution (the reading is
  the nearest count) with Gaussian noise of `noise_std` rad added before rounding;
- the motor driver may limit how fast the torque command changes (`torque_rate_limit`).

The PID's derivative then acts on the noisy, quantised angle; ITAE stays on the TRUE angle (it
scores how the leg moved, not what the encoder said). Everything is off by default, so that a
loop without `[loop]` is the ideal one the paper tuned on, bit for bit.

Rates. The control period is `control_every * timestep`. The model's physics step is 2 ms
(`models/exo_human.xml`), so a controller there runs at 500 Hz at most; a 1 kHz controller
needs `timestep = 0.001` (this section's key, which sets the model's `opt.timestep`).

Noise. Both engines read the same numbers: a table (T_control, 6) drawn on the host with NumPy's
`Generator` from (noise_seed, stream), never from a global state; the measured velocity's
(`velocity_noise_std`, read by the velocity form of the "ros2" law) from (noise_seed, stream, 1).
Tuning iteration k reads stream `tuning_stream(k)`, so a resumed run draws what an uninterrupted
one did; evaluation and the final scoring read `EVALUATION_STREAM`.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from exojax.core import pid_kernel

# The longest delay line: its room in the native loop's per-simulation state, which is laid out
# (and its compiled body cached) in exojax.core.pid_kernel.
MAX_DELAY = pid_kernel.MAX_DELAY

EVALUATION_STREAM = 0


@dataclasses.dataclass(frozen=True)
class LoopConfig:
    timestep: float = 0.0  # s, the physics step; 0 keeps the model's (2 ms for the built-in one)
    control_every: int = 1  # physics steps per controller update: the control period's multiple
    delay_periods: int = 0  # control periods from a command's computation to the motor
    encoder_counts: int = 0  # counts per revolution of the joint's encoder; 0: exact angle
    noise_std: float = 0.0  # rad, standard deviation of the angle's Gaussian noise; 0: none
    noise_seed: int = -1  # the noise's seed: required (0 or more) where noise_std > 0
    torque_rate_limit: float = 0.0  # N m/s, the most the command may change per second; 0: none
    # rad/s, standard deviation of the measured velocity's Gaussian noise (the velocity form of
    # the ros2 law reads it); 0: none. Not quantised (`exojax.core.pid.measure_velocity`).
    velocity_noise_std: float = 0.0

    @property
    def resolution(self) -> float:
        """rad per encoder count; 0 where the angle is read exactly."""
        return 2 * math.pi / self.encoder_counts if self.encoder_counts else 0.0


def default_loop_config() -> LoopConfig:
    return LoopConfig()


def tuning_stream(iteration: int) -> int:
    """The noise stream tuning iteration `iteration` (0-based) reads."""
    return iteration + 1


def control_updates(steps: int, control_every: int) -> int:
    """How many controller updates a horizon of `steps` physics steps holds (update n at step
    n * control_every)."""
    return -(-steps // control_every)


def noise_table(loop: LoopConfig, updates: int, stream: int, joints: int = 6) -> np.ndarray:
    """The measurement noise (updates, joints) rad of one stream; (0, joints) where none.

    The same (noise_seed, stream) gives the same table on every machine and engine.
    """
    if loop.noise_std == 0:
        return np.zeros((0, joints))
    rng = np.random.default_rng((loop.noise_seed, stream))
    return rng.normal(0.0, loop.noise_std, (updates, joints))


def velocity_noise_table(loop: LoopConfig, updates: int, stream: int, joints: int = 6):
    """The measured velocity's noise (updates, joints) rad/s of one stream; (0, joints) where
    none. Its own generator, (noise_seed, stream, 1), so the angle's table of the same stream
    (`noise_table`, (noise_seed, stream)) is the one it was without it."""
    if loop.velocity_noise_std == 0:
        return np.zeros((0, joints))
    rng = np.random.default_rng((loop.noise_seed, stream, 1))
    return rng.normal(0.0, loop.velocity_noise_std, (updates, joints))


def checks(loop: LoopConfig) -> list[tuple[bool, str]]:
    """(ok, one-line message) for every value of `[loop]` a run cannot use."""
    return [
        (loop.timestep >= 0, "loop.timestep must be 0 (the model's) or positive"),
        (loop.control_every >= 1, "loop.control_every must be at least 1"),
        (
            0 <= loop.delay_periods <= MAX_DELAY,
            f"loop.delay_periods must be a whole number of periods within [0, {MAX_DELAY}]",
        ),
        (loop.encoder_counts >= 0, "loop.encoder_counts must be 0 (exact angle) or positive"),
        (loop.noise_std >= 0, "loop.noise_std must not be negative"),
        (
            loop.noise_std == 0 or loop.noise_seed >= 0,
            "loop.noise_std needs loop.noise_seed (an integer, 0 or more)",
        ),
        (loop.velocity_noise_std >= 0, "loop.velocity_noise_std must not be negative"),
        (
            loop.velocity_noise_std == 0 or loop.noise_seed >= 0,
            "loop.velocity_noise_std needs loop.noise_seed (an integer, 0 or more)",
        ),
        (loop.torque_rate_limit >= 0, "loop.torque_rate_limit must be 0 (none) or positive"),
    ]
