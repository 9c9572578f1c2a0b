"""Latency and deadline bookkeeping shared by the real-time nodes. No rclpy.

:class:`LatencyStats` keeps the last ``window`` samples (s) and gives percentiles for
/diagnostics; :class:`MissRate` counts missed periods over the last second of periods, the
quantity the WARN threshold (more than 1 % missed) is about. :class:`InputWait` lets a
real-time consumer wait, boundedly, for the inputs of a state's own stamp.
:func:`realtime_scheduling` puts a process on SCHED_FIFO; :func:`idle_polling` keeps the CPUs
from halting while a real-time run lasts.
"""
from __future__ import annotations

import gc
import os
import subprocess
import sys
import threading
import time
from collections import deque
from contextlib import contextmanager

import numpy as np


def cpu_steal() -> tuple | None:
    """(steal, total) CPU time of the machine so far, in clock ticks, from /proc/stat: the time
    the hypervisor ran something else while a vCPU of this VM had work (what no scheduling
    inside the VM can get back); None where there is no /proc/stat. The difference of two
    readings gives the share of a stretch: the benchmarks print it next to their periods."""
    try:
        with open("/proc/stat", encoding="ascii") as f:
            fields = f.readline().split()
    except OSError:
        return None
    if not fields or fields[0] != "cpu" or len(fields) < 9:
        return None
    ticks = [int(v) for v in fields[1:9]]      # user nice system idle iowait irq softirq steal
    return ticks[7], sum(ticks)


def steal_share(before: tuple | None, after: tuple | None) -> float:
    """The steal share (%) of the CPU time between two :func:`cpu_steal` readings (NaN when
    either is None or no time passed)."""
    if before is None or after is None or after[1] <= before[1]:
        return float("nan")
    return 100.0 * (after[0] - before[0]) / (after[1] - before[1])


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


class InputWait:
    """Real time: a state waits at most ``wait`` s (wall clock) for the inputs that carry its
    own stamp (``keys``: e.g. P and D^ for the controller, P for the observer), then is answered
    from the freshest there are; it never blocks: ``start_timer()`` / ``cancel_timer()`` arm and
    disarm a one-shot timer the node owns, whose callback is :meth:`over`. ``answer(stamp,
    payload)`` is called exactly once per state, from :meth:`state`, :meth:`input` or
    :meth:`over`; a newer state answers a waiting one first. An input that missed a wait is not
    waited for again until one of its messages comes within the wait of its state (a dead
    producer costs one wait, not one per state). ``wait`` 0: every state answered at once.
    Thread-safe: composed, the timer's callback runs on the executor's thread while states and
    inputs come on the loop thread (a re-entrant lock, held while answering)."""

    def __init__(self, keys, wait: float, answer, start_timer=None, cancel_timer=None):
        self._lock = threading.RLock()
        self.keys = tuple(keys)
        self.wait = float(wait)
        self._answer = answer
        self._start, self._cancel = start_timer, cancel_timer
        self.latest = {}         # key -> (stamp, value), the freshest of each input
        self.late = set()        # inputs that missed a wait: not waited for until they come in time
        self.waited_out = 0      # states answered at the end of a wait without all their inputs
        self.pending = None      # (stamp, payload, wall time in) of the waiting state
        self._answered = None    # (stamp, wall time in) of the last answered state

    def waits_for(self) -> tuple:
        return tuple(k for k in self.keys if k not in self.late)

    def fresh(self, stamp: int) -> bool:
        """Every input waited for carries ``stamp``."""
        return all(self.latest.get(k, (None,))[0] == stamp for k in self.waits_for())

    def get(self, key):
        """(stamp, value) of the freshest ``key``, or None."""
        return self.latest.get(key)

    def state(self, stamp: int, payload) -> None:
        with self._lock:
            self._state(stamp, payload)

    def _state(self, stamp: int, payload) -> None:
        if self.pending is not None:
            self._over()
        now = time.monotonic()
        if self.wait > 0.0 and not self.fresh(stamp):
            self.pending = (stamp, payload, now)
            self._start()
            return
        self._done(stamp, payload, now)

    def input(self, key: str, stamp: int, value) -> None:
        with self._lock:
            self._input(key, stamp, value)

    def _input(self, key: str, stamp: int, value) -> None:
        old = self.latest.get(key)
        if old is None or stamp > old[0] or stamp == 0:
            self.latest[key] = (stamp, value)
        if key in self.late:
            a = self._answered
            if a is None or stamp > a[0] or (stamp == a[0] and time.monotonic() - a[1] <= self.wait):
                self.late.discard(key)             # in time again: waited for
        if self.pending is not None and stamp == self.pending[0] and self.fresh(stamp):
            self._cancel()
            stamp, payload, t_in = self.pending
            self._done(stamp, payload, t_in)

    def over(self) -> None:
        """The wait ended (the timer's callback, or a newer state): answered from the freshest."""
        with self._lock:
            self._over()

    def _over(self) -> None:
        if self.pending is None:
            return
        self._cancel()
        stamp, payload, t_in = self.pending
        self.late.update(k for k in self.waits_for() if self.latest.get(k, (None,))[0] != stamp)
        self.waited_out += 1
        self._done(stamp, payload, t_in)

    def take_pending(self):
        """The waiting state's (stamp, payload), no longer waiting (deactivation), or None."""
        with self._lock:
            if self.pending is None:
                return None
            self._cancel()
            stamp, payload, _t = self.pending
            self.pending = None
            return stamp, payload

    def reset(self, keep_from: int | None = None) -> None:
        """A new run: a waiting state (of the old run) is answered first; nothing late; only the
        inputs stamped ``keep_from`` (the new run's first state, whose inputs may come before
        it) are kept: the old run's, stamped later on a clock that stepped back, are not."""
        with self._lock:
            self._over()
            self.latest = {k: v for k, v in self.latest.items() if keep_from is not None and v[0] == keep_from}
        self.late.clear()
        self.pending = None
        self._answered = None

    def _done(self, stamp: int, payload, t_in: float) -> None:
        self.pending = None
        self._answered = (stamp, t_in)
        self._answer(stamp, payload)


def freeze_startup_heap() -> None:
    """What exists once a real-time node is configured (models, compiled kernels, message types,
    the reference) is never garbage: collected once, then moved out of the collector's reach
    (gc.freeze), so no generation-2 pass walks it again: a full pass over a node process's heap
    (~120 000 objects: rclpy, numba, Pinocchio, the models) takes 50-65 ms here, and in a
    real-time run it would show as a state answered that much late. Process-wide; a later call
    freezes what was added since. Young objects are still collected as before. Called by every
    managed node in real time at activation (umm_common.lifecycle) and by the recorder of a
    real-time run."""
    gc.collect()
    gc.freeze()


def warm_caller_lookup() -> None:
    """rclpy's logger names its caller through ``inspect`` (rcutils_logger._find_caller:
    getframeinfo, findsource, getmodule): the first call in a process looks up the file of every
    module imported so far (inspect.getmodule's cache), ~150 ms measured with a controller's
    modules; later calls only look at modules imported since. Done once at activation in real
    time, so a node's first log line in the loop (the controller's warning for a state without
    its P and D^) does not make that state's answer 150 ms late (measured: the first command of
    a 250 Hz run in separate processes came 75-210 ms after the first state, 20-50 states
    unanswered, a 40 mm tool error at the start)."""
    import inspect
    inspect.getframeinfo(sys._getframe())      # what _find_caller calls (findsource -> getmodule)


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


#: one idle poller: dies with its parent (PR_SET_PDEATHSIG, and a parent already gone), then
#: spins on SCHED_IDLE, the class that runs only on a CPU that has nothing else to run
_POLLER = ("import ctypes, os, signal, sys\n"
           "ctypes.CDLL(None).prctl(1, int(signal.SIGKILL))\n"
           "os.getppid() == int(sys.argv[1]) or sys.exit(0)\n"
           "os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))\n"
           "while True:\n"
           "    pass\n")


def _wait_polling(procs, limit: float = 2.0) -> int:
    """Wait until every poller runs on SCHED_IDLE (a fresh interpreter takes tens of ms to get
    there), at most ``limit`` s; how many do."""
    end = time.monotonic() + limit
    while True:
        ready = 0
        for p in procs:
            try:
                ready += p.poll() is None and os.sched_getscheduler(p.pid) == os.SCHED_IDLE
            except OSError:          # gone already
                pass
        if ready == len(procs) or time.monotonic() >= end or all(p.poll() is not None for p in procs):
            return ready
        time.sleep(0.005)


@contextmanager
def idle_polling(count: int | None = None, report=print, dma_latency: bool = True):
    """For the ``with`` block, no CPU halts when it runs out of work: one poller process per CPU
    (``count``, default every CPU) spinning on SCHED_IDLE, which any other thread preempts at
    once, so an idle CPU polls instead of halting (the kernel's ``idle=poll``, for a machine where
    the boot line cannot be changed), and /dev/cpu_dma_latency held at 0 (no deep C-states, where
    the kernel has a cpuidle driver and lets this process write it). Why: on a virtual machine a
    halted vCPU goes back to the hypervisor, and the timer or the message that should wake a
    real-time thread waits for the vCPU to be scheduled again (benchmarks/bench_wakeup.py
    measures it). The cost: every CPU shows busy, and a laptop or a vehicle's battery pays for
    it; under a cgroup CPU quota the pollers' time counts against it. One poller per CPU this
    process may run on (its affinity). Where the system refuses (no SCHED_IDLE, not Linux)
    ``report`` gets one line and the block runs as it would without. ``dma_latency`` False: the
    pollers alone (benchmarks/bench_wakeup.py measures the two apart). The block starts once
    every poller spins on SCHED_IDLE (at most 2 s; ``report`` says how many did when not all).
    Yields the number of pollers started."""
    procs = []
    dma = None
    try:
        if sys.platform.startswith("linux"):
            if dma_latency:
                try:
                    dma = open("/dev/cpu_dma_latency", "wb", buffering=0)
                    dma.write((0).to_bytes(4, sys.byteorder))
                except OSError:
                    if dma is not None:      # not writable here: the pollers alone
                        dma.close()
                    dma = None
            cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
            for _ in range(count if count is not None else cpus):
                try:
                    procs.append(subprocess.Popen([sys.executable, "-c", _POLLER, str(os.getpid())],
                                                  stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                                  stderr=subprocess.DEVNULL))
                except OSError as exc:
                    report(f"idle polling: a poller did not start ({exc}); CPUs may halt when idle")
                    break
            polling = _wait_polling(procs)
            if polling < len(procs):
                report(f"idle polling: {polling} of {len(procs)} pollers on SCHED_IDLE within 2 s; "
                       "CPUs may halt when idle")
        else:
            report("idle polling: Linux only; CPUs halt when idle as usual")
        yield len(procs)
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.wait()
        if dma is not None:
            dma.close()
