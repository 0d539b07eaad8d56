"""throughput.png: physics steps per second against the batch, per engine."""

from __future__ import annotations

import pathlib


def plot(rows, path: pathlib.Path, title: str) -> None:
    import matplotlib.pyplot as plt  # noqa: PLC0415

    from exojax.runs import plots  # noqa: PLC0415, F401  (sets the headless backend)

    fig, ax = plt.subplots(figsize=(6.4, 4.0), layout="constrained")
    for backend, marker in (("mjx", "o"), ("mujoco", "s"), ("mujoco_open_loop", "^")):
        sel = sorted((r for r in rows if r["backend"] == backend), key=lambda r: r["batch"])
        if sel:
            ax.plot(
                [r["batch"] for r in sel],
                [r["steps_per_s"] for r in sel],
                marker=marker,
                label=f"{backend} ({sel[0]['device']})",
            )
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("simulations in the batch")
    ax.set_ylabel("physics steps per second (all simulations)")
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.savefig(path, dpi=120)
    plt.close(fig)
