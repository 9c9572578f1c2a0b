"""Latency and deadline bookkeeping shared by the real-time nodes. No rclpy.

:class:`LatencyStats` keeps the last ``window`` samples (s) and gives percentiles for
/diagnostics; :class:`MissRate` counts missed periods over the last second of periods, the
quantity the WARN threshold (more than 1 % missed) is about. :func:`realtime_scheduling`
puts a process on SCHED_FIFO.
"""
from __future__ import annotations

import os
import sys
from collections import deque
from contextlib import contextmanager

import numpy as np


class LatencyStats:
    """A ring of the last ``window`` samples plus totals over the whole run. The whole-run
    sample is bounded (``keep`` values): past it, every other kept value is dropped and only
    every 2nd, 4th, ... new one kept, so a run of hours on real drives does not grow memory
    (runs shorter than ``keep`` samples keep all of them: percentiles exact)."""

    def __init__(self, window: int = 1000, keep: int = 1_000_000):
        self._ring = np.zeros(int(window))
        self._n = 0
        self.count = 0
        self.max = 0.0
        self.all = []            # the whole run's sample, thinned past ``keep`` (end-of-run summary)
        self._keep = int(keep)
        self._stride = 1

    def add(self, value: float) -> None:
        self._ring[self._n % self._ring.shape[0]] = value
        self._n += 1
        self.count += 1
        if self.count % self._stride == 0:
            self.all.append(value)
            if len(self.all) >= self._keep:
                del self.all[1::2]
                self._stride *= 2
        if value > self.max:
            self.max = value

    def percentiles(self, qs=(50.0, 99.0, 99.9), whole_run: bool = False) -> dict:
        """{"p50": s, "p99": s, ...} over the window (or the whole run); NaN when empty."""
        data = np.asarray(self.all) if whole_run else self._ring[:min(self._n, self._ring.shape[0])]
        if data.size == 0:
            return {f"p{q:g}": float("nan") for q in qs}
        vals = np.percentile(data, qs)
        return {f"p{q:g}": float(v) for q, v in zip(qs, vals)}

    def fields_ms(self, prefix: str, qs=(50.0, 99.0)) -> dict:
        """/diagnostics values of the window in ms: ``<prefix>_p50_ms``, ``<prefix>_p99_ms``, ...,
        ``<prefix>_max_ms`` (over the run), rounded to 0.1 us."""
        out = {f"{prefix}_{k}_ms": round(1e3 * v, 4) for k, v in self.percentiles(qs).items()}
        out[f"{prefix}_max_ms"] = round(1e3 * self.max, 4)
        return out


class MissRate:
    """Missed periods among the last ``window`` periods (1 s at the control rate)."""

    def __init__(self, window: int):
        self.window = max(1, int(window))
        self._events = deque()       # (period index, missed count)
        self._in_window = 0
        self.total = 0

    def add(self, k: int, missed: int) -> None:
        if missed > 0:
            self._events.append((k, missed))
            self._in_window += missed
            self.total += missed
        while self._events and self._events[0][0] <= k - self.window:
            self._in_window -= self._events.popleft()[1]

    @property
    def fraction(self) -> float:
        return self._in_window / self.window


#: s: a sample interval below this carries no new information (a repeated or denormal stamp
#: difference); the cores (PID, observer, filtered derivatives) treat it like dt = 0 instead of
#: dividing by it.
MIN_SAMPLE_INTERVAL = 1e-9


#: s, sys.setswitchinterval while a process runs on SCHED_FIFO (realtime_scheduling)
GIL_SWITCH_INTERVAL = 0.0002


@contextmanager
def realtime_scheduling(priority: int, report=print):
    """Every thread of this process (the middleware's included: ``chrt --all-tasks``) on
    SCHED_FIFO at ``priority`` (1-99) for the ``with`` block, then back to what each had; threads
    started inside it inherit it (pthread's default). ``priority`` 0 changes nothing. Where the
    system refuses (no CAP_SYS_NICE, no rtprio limit) ``report`` gets one line saying so and the
    block runs on normal scheduling. Linux only (elsewhere: reported, nothing changed). Also
    hands the GIL over within ``GIL_SWITCH_INTERVAL`` for the block (measured: fewer missed
    periods of a composed 1 kHz loop whose executor thread publishes /diagnostics)."""
    saved = []
    switch = sys.getswitchinterval()
    if priority > 0:
        try:
            for tid in sorted(int(t) for t in os.listdir("/proc/self/task")):
                try:
                    old = (os.sched_getscheduler(tid), os.sched_getparam(tid))
                    os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(int(priority)))
                except ProcessLookupError:       # a thread that has just ended
                    continue
                saved.append((tid, old))
        except (OSError, AttributeError) as exc:
            _restore(saved)
            saved = []
            report(f"realtime_priority {priority}: SCHED_FIFO refused ({exc}); normal scheduling")
    if saved:
        # the GIL handed over within 0.2 ms (CPython's default 5 ms): a thread of the executor
        # (timers, /diagnostics reports) then delays the real-time loop's thread by that at most
        sys.setswitchinterval(GIL_SWITCH_INTERVAL)
    try:
        yield bool(saved)
    finally:
        _restore(saved)
        sys.setswitchinterval(switch)


def _restore(saved) -> None:
    for tid, (policy, param) in saved:
        try:
            os.sched_setscheduler(tid, policy, param)
        except OSError:                          # the thread has ended
            pass
    if saved:
        # threads started within the block (they inherited SCHED_FIFO) go back to normal too
        known = {tid for tid, _ in saved}
        try:
            for tid in (int(t) for t in os.listdir("/proc/self/task")):
                if tid not in known:
                    try:
                        os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
                    except OSError:
                        pass
        except OSError:
            pass
