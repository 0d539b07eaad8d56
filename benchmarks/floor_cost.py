"""What the margin floor adds to an iteration: its penalty factor for 31 gain sets (the paper's
30 particles and the best set) on experiments/hardware.toml's loops, the mean of 10 calls
after one warm-up. Run from the repository root: python benchmarks/floor_cost.py
"""

import time

import numpy as np

from exojax import config
from exojax.control import margin_floor

c = config.load("experiments/hardware.toml")
t = config.build_task(c)
f = margin_floor.MarginFloor.of_task(t, c.gait.period, c.zn)
# Z-N's gains on the paper's subject, scattered by up to e-fold per gain.
g = np.array([[110.5, 278.0, 11.0], [83.1, 350.5, 4.93], [30.2, 285.3, 0.80]])
sets = g[None] * np.exp(np.random.default_rng(0).uniform(-1, 1, (31, 3, 3)))
f.factor(sets)
s = time.perf_counter()
for _ in range(10):
    f.factor(sets)
print(f"{(time.perf_counter() - s) / 10 * 1e3:.0f} ms for 31 sets")
