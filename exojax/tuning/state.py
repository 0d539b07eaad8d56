"""What the tuning loop carries between iterations and every checkpoint holds.

For R runs: per group of runs sharing one jitted update (`groups`), the stacked swarm states and
keys; per run, the best set rolled out together (`combined_*`) and the history. One checkpoint
holds all runs. A single tune (one run) keeps the layout its checkpoints have always had
(`swarm`, `key`, `combined` {gains, itae} and a plain history), so a run started by an earlier
exojax resumes; several runs are saved as `swarms`, `keys`, `combined` {gains, itae, total} and
{"runs": [history, ...]}.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from exojax.core import gainset, risk
from exojax.engines.choice import rollouts_per_iteration
from exojax.optim import swarm
from exojax.runs import checkpoint


@dataclasses.dataclass(frozen=True, eq=False)
class Run:
    """One tuning run of a batch.

    Attributes:
        scenarios: indices into the batch's tasks it is scored on (one for a patient's own tune).
        swarm: its swarm settings (method, particles, iterations, restarts, ...).
        seed: its PRNG seed, as `[run] seed`.
        zn_gains: (K, 3) the Z-N gains its swarms are centred on; (K, 4) with each group's
            filter Tf (s) where `tau_bounds` is set.
        mode: "per_joint", "joint" or "cooperative".
        aggregate: over several scenarios, "mean", "max" or "cvar" (see `exojax.core.risk`).
        alpha: CVaR's tail fraction.
        tau_bounds: (lo, hi) s, the box of each group's filter Tf, tuned with the gains
            (`[control] tune_derivative_tau`); None: the gains alone.
        floor_over: over several scenarios held to margin floors, how each group's factors on
            them become one (`exojax.tuning.floors`): "max" (the worst), "mean" or "cvar".
    """

    scenarios: tuple[int, ...]
    swarm: swarm.SwarmConfig
    seed: int
    zn_gains: np.ndarray
    mode: str = "per_joint"
    aggregate: str = "mean"
    alpha: float = 0.1
    tau_bounds: tuple[float, float] | None = None
    floor_over: str = "max"

    @property
    def columns(self) -> int:
        """C of the gain sets (K, C): 3 (Kp, Ki, Kd), or 4 with the filter's Tf."""
        return 3 if self.tau_bounds is None else 4

    @property
    def rollouts(self) -> int:
        """Rollouts per scenario and iteration: its particles and the bests rolled out together."""
        return rollouts_per_iteration(
            self.mode, self.swarm.particles, len(self.zn_gains), self.swarm.restarts
        )

    def reduce(self, values) -> np.ndarray:
        """Values over this run's scenarios (axis 0) as one, by its aggregate."""
        return risk.aggregate(values, self.aggregate, self.alpha, axis=0)

    def best_set(self, state) -> jax.Array:
        """The global best of every swarm of `state` as one gain set (K, 3); with restarts, every
        group's from the start that scored it lowest."""
        return swarm.best_set(
            state.global_position,
            self.mode,
            state.global_fitness,
            self.swarm.restarts,
            self.columns,
        )


def swarm_names(mode: str, groups: int = 3) -> tuple[str, ...]:
    """History's name of each swarm: one per joint kind (3) or joint (6), or "total" for one."""
    return ("total",) if mode == "joint" else gainset.group_names(groups)


def empty_history(names) -> dict:
    """history.json's lists before the first iteration, for swarms named `names`."""
    keys = ("combined", "w", "c1", "c2", "iteration_s", "host_s", "elapsed_s")
    return {"best": {n: [] for n in names}, **{k: [] for k in keys}}


def groups_of(runs: Sequence[Run]) -> list[tuple[swarm.SwarmConfig, str, list[int]]]:
    """Runs sharing one jitted update: (swarm settings, mode, run indices), in first-seen order;
    the runs of a group share their Tf box too (`Run.tau_bounds`)."""
    groups: dict = {}
    for i, r in enumerate(runs):
        groups.setdefault((r.swarm, r.mode, r.tau_bounds), []).append(i)
    return [(config, mode, members) for (config, mode, _), members in groups.items()]


class Batch:
    """The swarms, keys, best sets rolled out together and histories of every run."""

    def __init__(self, runs: Sequence[Run]):
        self.runs = list(runs)
        self.groups = groups_of(runs)
        self.states, self.keys = [], []
        for config, mode, members in self.groups:
            states, keys = [], []
            for i in members:  # each run's key split alone, so who else runs never matters
                key, key_init = jax.random.split(jax.random.key(runs[i].seed))
                center = swarm.swarm_center(jnp.asarray(runs[i].zn_gains, jnp.float32), mode)
                tau_bounds = runs[i].tau_bounds
                states.append(swarm.init(key_init, jnp.asarray(center), config, tau_bounds))
                keys.append(key)
            self.states.append(jax.tree.map(lambda *x: jnp.stack(x), *states))
            self.keys.append(jnp.stack(keys))
        groups_k = len(runs[0].zn_gains)
        # The lowest-total gain set yet rolled out as one set (the first is Z-N itself). Its ITAE
        # is float64 whatever the engine, so that a restored record compares as the live one did.
        self.combined_gains = np.stack([np.asarray(r.zn_gains, np.float32) for r in runs])
        self.combined_itae = np.full((len(runs), groups_k), np.inf)
        self.combined_total = np.full(len(runs), np.inf)
        self.names = [swarm_names(r.mode, groups_k) for r in runs]
        self.history = [empty_history(names) for names in self.names]

    @property
    def single(self) -> bool:
        """One run over one scenario (a tune): checkpointed in a single tune's own layout, whose
        record total is its ITAE summed; a robust set alone keeps the batch's."""
        return len(self.runs) == 1 and len(self.runs[0].scenarios) == 1

    def snapshot(self) -> dict:
        if self.single:
            return {
                "swarm": jax.tree.map(lambda x: x[0], self.states[0]),
                "key": checkpoint.key_data(self.keys[0][0]),
                "combined": {"gains": self.combined_gains[0], "itae": self.combined_itae[0]},
            }
        return {
            "swarms": list(self.states),
            "keys": [checkpoint.key_data(k) for k in self.keys],
            "combined": {
                "gains": self.combined_gains,
                "itae": self.combined_itae,
                "total": self.combined_total,
            },
        }

    def histories(self):
        """What is saved beside a checkpoint: one run's history, or every run's."""
        return self.history[0] if self.single else {"runs": self.history}

    def restore(self, checkpoints: checkpoint.Checkpoints) -> int:
        """Take the last checkpoint's state, if there is one; the first iteration left to run."""
        last = checkpoints.latest()
        if last is None:
            return 0
        live = self.snapshot()
        restored, history = checkpoints.restore(last, live)
        if self.single:
            restored = {
                "swarms": [jax.tree.map(lambda x: np.asarray(x)[None], restored["swarm"])],
                "keys": [np.asarray(restored["key"])[None]],
                "combined": {
                    "gains": np.asarray(restored["combined"]["gains"])[None],
                    "itae": np.asarray(restored["combined"]["itae"])[None],
                    # One scenario: the record's total is its ITAE summed
                    # (`exojax.tuning.loop._Iterations._record`).
                    "total": np.asarray(restored["combined"]["itae"], np.float64).sum()[None],
                },
            }
            history = {"runs": [history]}
        # Each group's leaves in its live state's structure: a SwarmState, or a CMAState with
        # evosax's state inside, whichever its method started.
        self.states = [
            jax.tree.unflatten(jax.tree.structure(state), [jnp.asarray(x) for x in leaves])
            for state, leaves in zip(
                self.states, (jax.tree.leaves(s) for s in restored["swarms"]), strict=True
            )
        ]
        self.keys = [jax.random.wrap_key_data(jnp.asarray(k)) for k in restored["keys"]]
        self.combined_gains = np.array(restored["combined"]["gains"])
        self.combined_itae = np.array(restored["combined"]["itae"])
        self.combined_total = np.array(restored["combined"]["total"])
        self.history = list(history["runs"])
        for h in self.history:  # saved before host_s was kept: None for those iterations
            h.setdefault("host_s", [None] * len(h["iteration_s"]))
        return last + 1

    def best_fitness(self) -> list[np.ndarray]:
        """Every run's swarms' best fitness (G,), one per group of gains with restarts, read
        back once per group of runs."""
        out: list = [None] * len(self.runs)
        for g, (config, _, members) in enumerate(self.groups):
            # (runs, restarts G) -> (runs, G), every run at once, then one copy to the host.
            best = np.asarray(
                swarm.best_fitness_per_group(self.states[g].global_fitness, config.restarts)
            )
            for j, i in enumerate(members):
                out[i] = best[j]
        return out

    def state_of(self, run: int):
        """Run `run`'s own swarm state, out of its group's stack."""
        for g, (_, _, members) in enumerate(self.groups):
            if run in members:
                j = members.index(run)
                return jax.tree.map(lambda x, j=j: x[j], self.states[g])
        raise IndexError(run)
