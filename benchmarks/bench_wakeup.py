"""The machine's wake-up floor for a 1 kHz loop: what no node can do better than.

    python benchmarks/bench_wakeup.py [--seconds 10] [--period 0.001] [--priority 50] [--repeats 3]

A cyclictest in Python: one thread waits for absolute deadlines t0 + k dt the way sim_node's
real-time loop does (``threading.Event.wait`` up to the deadline) and records how late it woke,
with nothing else to do. Variants, each measured in the same run:

- ``event``: Event.wait to the deadline, normal scheduling (sim_node with ``realtime_priority: 0``);
- ``event, SCHED_FIFO``: the same on SCHED_FIFO at ``--priority`` (what ``--realtime`` asks for);
- ``event, SCHED_FIFO, busy other core``: the same while another process keeps a core busy;
- ``event, SCHED_FIFO, GIL``: the same while a second thread of this process runs Python
  (the composed deployment's executor thread: the loop must get the GIL back).

A period is *missed* as sim_node counts it: woken more than one period after its deadline. If
the bare loop misses periods here, the target "<= 0.1 % missed" of a loop that also has work to
do cannot be met on this machine whatever the nodes do. Measured, not asserted.
"""
from __future__ import annotations

import argparse
import multiprocessing
import os
import statistics
import sys
import threading
import time
from contextlib import nullcontext

import numpy as np

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
sys.path.insert(0, os.path.join(ROOT, "src", "umm_common"))

from umm_common.timing import cpu_steal, idle_polling, realtime_scheduling, steal_share  # noqa: E402


def wake_loop(seconds: float, period: float) -> np.ndarray:
    """Lateness (s) of every wake-up of an absolute-deadline loop, as sim_node waits."""
    event = threading.Event()
    n = int(seconds / period)
    late = np.empty(n)
    t0 = time.monotonic()
    for k in range(n):
        deadline = t0 + (k + 1) * period
        while True:
            pause = deadline - time.monotonic()
            if pause <= 0.0:
                break
            event.wait(pause)
        late[k] = time.monotonic() - deadline
    return late


def _spin(stop):
    while not stop.is_set():
        pass


def _python_work(stop):
    x = 0
    while not stop.is_set():
        x = (x + 1) % 1000003


def run_variant(name: str, seconds: float, period: float, priority: int) -> np.ndarray:
    stop_p = multiprocessing.Event()
    stop_t = threading.Event()
    extra = []
    if "busy other core" in name:
        extra.append(multiprocessing.Process(target=_spin, args=(stop_p,), daemon=True))
    # the launcher's --idle-poll pollers, without its cpu_dma_latency (a variant of its own)
    pollers = (idle_polling(report=lambda s: print(s, file=sys.stderr), dma_latency=False)
               if "idle pollers" in name else nullcontext())
    dma = None
    if "cpu_dma_latency" in name:
        try:
            dma = open("/dev/cpu_dma_latency", "wb", buffering=0)
            dma.write((0).to_bytes(4, sys.byteorder))
        except OSError as exc:
            print(f"/dev/cpu_dma_latency: {exc}", file=sys.stderr)
    if "GIL" in name:
        extra.append(threading.Thread(target=_python_work, args=(stop_t,), daemon=True))
    for e in extra:
        e.start()
    try:
        with pollers, realtime_scheduling(priority if "FIFO" in name else 0,
                                          report=lambda s: print(s, file=sys.stderr)):
            if "GIL" in name:     # the worker thread is normal scheduling, as the executor's would be
                for tid in (int(t) for t in os.listdir("/proc/self/task")):
                    if tid != threading.get_native_id():
                        try:
                            os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
                        except OSError:
                            pass
            return wake_loop(seconds, period)
    finally:
        stop_p.set()
        stop_t.set()
        if dma is not None:
            dma.close()
        for e in extra:
            e.join(timeout=2)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--period", type=float, default=0.001)
    ap.add_argument("--priority", type=int, default=50)
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    variants = ["event", "event, SCHED_FIFO", "event, SCHED_FIFO, cpu_dma_latency 0",
                "event, SCHED_FIFO, busy other core", "event, SCHED_FIFO, idle pollers",
                "event, SCHED_FIFO, GIL", "event, SCHED_FIFO, GIL, idle pollers"]
    rows = {v: [] for v in variants}
    steal = {v: [] for v in variants}
    for _r in range(a.repeats):
        for v in variants:               # alternated: the VM's speed drifts within minutes
            before = cpu_steal()
            late = run_variant(v, a.seconds, a.period, a.priority)
            steal[v].append(steal_share(before, cpu_steal()))
            rows[v].append(late)
    print(f"{a.repeats} x {a.seconds:g} s at {a.period * 1e3:g} ms per variant, alternated; "
          f"lateness of the wake-up after its deadline; missed = later than one period")
    print()
    print("| loop | lateness p50 / p99 / p99.9 / max, ms | missed periods, median (min-max) "
          "| wake-ups later than 0.3 ms | host steal, % of CPU time |")
    print("|---|---|---|---|---|")
    for v in variants:
        allv = np.concatenate(rows[v]) * 1e3
        p50, p99, p999 = np.percentile(allv, [50, 99, 99.9])
        miss = [100.0 * np.mean(r > a.period) for r in rows[v]]
        over = 100.0 * np.mean(allv > 0.3)
        print(f"| {v} | {p50:.3f} / {p99:.3f} / {p999:.3f} / {allv.max():.3f} | "
              f"{statistics.median(miss):.2f} % ({min(miss):.2f}-{max(miss):.2f}) | {over:.2f} % | "
              f"{statistics.median(steal[v]):.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
