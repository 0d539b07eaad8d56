"""Progress of long work (Z-N, a tune's iterations, evaluations) on stderr.

On a terminal a tqdm bar, redrawn in place; elsewhere (a CI log, `nohup`, a file) tqdm's bar
would be a stream of carriage returns, so there a plain line is written each time another
`every` of the work is done, and at the end.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO


def _format(values: dict) -> str:
    return " ".join(
        f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in values.items()
    )


class Progress:
    """`total` steps of one piece of work, reported as they finish.

    Args:
        total: steps in all.
        desc: what is being done, e.g. "tune" or "Z-N".
        stream: where to report; stderr by default.
        every: in a log, the fraction of the work between two lines.
        interactive: redraw a bar in place; by default when `stream` is a terminal.
    """

    def __init__(
        self,
        total: int,
        desc: str,
        stream: TextIO | None = None,
        every: float = 0.05,
        interactive: bool | None = None,
    ):
        self.total, self.desc = max(int(total), 1), desc
        self.stream = sys.stderr if stream is None else stream
        if interactive is None:
            isatty = getattr(self.stream, "isatty", None)
            interactive = bool(isatty and isatty())
        self._bar = None
        if interactive:
            from tqdm import tqdm  # noqa: PLC0415  (only where a bar is drawn)

            self._bar = tqdm(total=self.total, desc=desc, file=self.stream, dynamic_ncols=True)
        self._every = max(1, round(every * self.total))
        self._next = self._every
        self._start = time.perf_counter()
        # Steps done before this invocation's first: a resumed run's rate counts its own only.
        self._done_before = None

    def update(self, done: int, **status) -> None:
        """`done` steps finished so far (a resumed run starts above 0); `status` is shown."""
        now = time.perf_counter()
        if self._done_before is None:
            self._done_before = max(done - 1, 0)
        if self._bar is not None:
            self._bar.update(done - self._bar.n)
            if status:
                self._bar.set_postfix_str(_format(status), refresh=True)
            return
        if done < self._next and done < self.total:
            return
        while self._next <= done:
            self._next += self._every
        rate = (done - self._done_before) / max(now - self._start, 1e-9)
        left = (self.total - done) / rate if rate > 0 else float("nan")
        line = f"{self.desc}: {done}/{self.total} ({100 * done / self.total:.0f} %)"
        if status:
            line += f"  {_format(status)}"
        line += f"  {_interval(now - self._start)} elapsed"
        if done < self.total:
            line += f", {_interval(left)} left"
        self.stream.write(line + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def callback(desc: str, stream: TextIO | None = None):
    """`report(done, total, status)` drawing one Progress, made at the first report, closed at
    the last: the form the core's long loops (Z-N, a tune's iterations) report through."""
    bars: list[Progress] = []

    def report(done: int, total: int, status: dict) -> None:
        if not bars:
            bars.append(Progress(total, desc, stream))
        bars[0].update(done, **status)
        if done >= total:
            bars[0].close()

    return report


def iterations(desc: str, stream: TextIO | None = None):
    """A tune's `progress(k, K, best ITAE per swarm, seconds)` as a Progress."""
    report = callback(desc, stream)
    return lambda k, total, best, seconds: report(k, total, best)


def _interval(seconds: float) -> str:
    if seconds != seconds:  # nan: no rate yet
        return "?"
    from tqdm import tqdm  # noqa: PLC0415

    return tqdm.format_interval(seconds)
