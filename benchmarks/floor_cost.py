"""What the margin floor adds to an iteration: its penalty factor for 31 gain sets (the paper's
30 particles and the best set) on experiments/hardware.toml's loops, the mean of 10 calls
after one warm-up; with --worlds W, the factors of W floors (a robust tune's worlds, here the
one task's loops W times) by `margin_floor.factors` on one thread and on --threads.

    python benchmarks/floor_cost.py                          # one floor
    python benchmarks/floor_cost.py --worlds 64 --threads 16 # 64 floors, serial and threaded
"""

import argparse
import os
import time

import numpy as np

from exojax import config
from exojax.control import margin_floor

p = argparse.ArgumentParser()
p.add_argument("--worlds", type=int, default=0)
p.add_argument("--threads", type=int, default=os.cpu_count())
p.add_argument("--repeats", type=int, default=10)
args = p.parse_args()
c = config.load("experiments/hardware.toml")
t = config.build_task(c)
f = margin_floor.MarginFloor.of_task(t, c.gait.period, c.zn)
# Z-N's gains on the paper's subject, scattered by up to e-fold per gain.
g = np.array([[110.5, 278.0, 11.0], [83.1, 350.5, 4.93], [30.2, 285.3, 0.80]])
sets = g[None] * np.exp(np.random.default_rng(0).uniform(-1, 1, (31, 3, 3)))


def mean_s(call, repeats):
    call()
    s = time.perf_counter()
    for _ in range(repeats):
        call()
    return (time.perf_counter() - s) / repeats


if not args.worlds:
    print(f"{mean_s(lambda: f.factor(sets), args.repeats) * 1e3:.0f} ms for 31 sets")
else:
    jobs = [(f, sets)] * args.worlds
    for threads in (1, args.threads):
        s = mean_s(lambda n=threads: margin_floor.factors(jobs, n), args.repeats)
        print(f"{s * 1e3:.0f} ms for 31 sets x {args.worlds} floors on {threads} threads")
