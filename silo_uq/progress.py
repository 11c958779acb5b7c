"""Progress of a long stage on stderr: a tqdm bar on a terminal; in a log
file or a CI log (no terminal) one line every ``SILO_UQ_PROGRESS_SECONDS``
seconds (10 by default), so that a 3-minute run is never silent.

The total may change as the stage learns how long it takes (the MCMC
expects to converge at a step it re-estimates at every check), and the ETA
is the remaining work at the rate measured so far."""
from __future__ import annotations

import math
import os
import sys
import time
from contextlib import contextmanager


def _interval() -> float:
    try:
        return max(0.0, float(os.environ.get("SILO_UQ_PROGRESS_SECONDS", "10")))
    except ValueError:
        return 10.0


def _duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    seconds = max(0, round(seconds))
    return f"{seconds // 60}m{seconds % 60:02d}s" if seconds >= 60 else f"{seconds}s"


class Progress:
    """``update(done, total=None, **fields)`` as work completes; ``close()`` at the end.

    ``what`` names the stage ("MCMC"), ``unit`` the work ("step", "run");
    ``fields`` are shown beside the count (e.g. tau=9.1, R-hat=1.02)."""

    def __init__(self, what: str, total: int, unit: str, stream=None, start: str = ""):
        self.what, self.total, self.unit = what, total, unit
        self.stream = stream or sys.stderr
        self.started = time.perf_counter()
        self.first = None  # (time, done) of the first update: the rate excludes a start-up (the MAP search)
        self.done, self.last_line, self.fields, self.printed = 0, -math.inf, {}, True
        self.bar = None
        if self.stream.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc=what, unit=unit, file=self.stream, leave=False)
        else:
            print(f"{what}: {start or f'{total:,} {unit}s'}", file=self.stream, flush=True)

    def eta(self) -> float:
        """Seconds to the (current) total at the rate since the first update."""
        if self.first is None or self.done <= self.first[1]:
            return math.inf
        rate = (self.done - self.first[1]) / (time.perf_counter() - self.first[0])
        return (self.total - self.done) / rate

    def update(self, done: int, total: int | None = None, **fields) -> None:
        now = time.perf_counter()
        if self.first is None:
            self.first = (now, done)
        self.done, self.total = done, total or self.total
        self.fields = {k: v for k, v in fields.items() if v is not None}
        if self.bar is not None:
            self.bar.total = self.total
            self.bar.update(done - self.bar.n)
            self.bar.set_postfix(self.fields | {"ETA": _duration(self.eta())}, refresh=True)
            return
        self.printed = now - self.last_line >= _interval()
        if self.printed:
            self.last_line = now
            self._line(now)

    def _line(self, now):
        parts = [f"{self.what}: {self.unit} {self.done:,}/{self.total:,}"] + [f"{k} {v}" for k, v in self.fields.items()]
        parts += [f"{_duration(now - self.started)} elapsed", f"ETA {_duration(self.eta())}"]
        print(", ".join(parts), file=self.stream, flush=True)

    def close(self) -> None:
        """End the bar; in a log, the last update's line if it was not printed."""
        if self.bar is not None:
            self.bar.close()
        elif not self.printed:
            self._line(time.perf_counter())


def mcmc_progress(max_steps: int, min_ess: float, stream=None, what: str = "MCMC"):
    """(progress, close) of a calibration: ``progress`` takes each
    :class:`~silo_uq.uq.sampler.Check`; the total shown is the step at
    which the chain is expected to converge; ``what`` names the chain on
    every line (e.g. the variant being sampled)."""
    bar = Progress(what, max_steps, "step", stream=stream,
                   start=f"at most {max_steps:,} steps, until R-hat <= 1.01 and bulk ESS >= {min_ess:g} (a search of "
                         "the posterior's mode first, if a new chain)")

    def shown(value, form):
        return format(value, form) if math.isfinite(value) else None

    def progress(check):
        bar.update(check.step, check.expected_steps, tau=shown(check.tau, ".1f"),
                   **{"R-hat": shown(check.rhat, ".3f")}, ESS=shown(check.ess, ".0f"))

    return progress, bar.close


@contextmanager
def count_progress(total: int, what: str, unit: str = "run", shown: bool = True):
    """A count of ``total`` ``unit`` items on stderr, as a context: yields
    ``step()``, to call once per item done (None when not ``shown``)."""
    if not shown:
        yield None
        return
    bar = Progress(what, total, unit)
    count = iter(range(1, total + 1))
    try:
        yield lambda: bar.update(next(count))
    finally:
        bar.close()
