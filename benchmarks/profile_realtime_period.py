"""Where a composed real-time period goes, and what the missed ones had before them.

    python benchmarks/profile_realtime_period.py [--duration 3] [--period 0.001] [--mode acd_observer_ff]

The paper circle composed in this process (as ``bench_realtime.py --in-process``: every node
and the recorder in one executor, intra-process delivery, SCHED_FIFO where allowed), with the
chain's callbacks, the simulator's state publish and integration and the garbage collector's
passes timed (one monotonic pair per call, ~1 us each, so the run is a little slower than
unprofiled). Prints the mean time per period of each, the missed periods (woken more than a
period after the deadline, as sim_node counts them) and, for each, whether the periods before
it were already late (an overrun carried from period to period) or it came from one long
period, and the collector's passes inside the loop. Measured, not asserted.
"""
from __future__ import annotations

import argparse
import collections
import gc
import os
import statistics
import sys
import threading
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import bench_realtime as br  # noqa: E402
from umm_bringup import composition, launcher  # noqa: E402
from umm_bringup.inprocess import run_in_process  # noqa: E402
from umm_sim import sim_node  # noqa: E402

EVENTS = collections.deque(maxlen=5_000_000)    # (start, end, name)
WAKES = []                                       # (time, lateness s)
THREADS = {}                                     # "start" / "end" of the loop: thread_cpu()
clock = time.monotonic


def timed(name, f):
    def call(*a, **k):
        t = clock()
        try:
            return f(*a, **k)
        finally:
            EVENTS.append((t, clock(), name))
    return call


def instrument() -> None:
    wrap = composition.IntraProcess._wrap

    def _wrap(self, pub, callbacks, recorders=()):
        callbacks = tuple((n, timed(f"{n.get_name()} <- {pub.topic_name}", cb)) for n, cb in callbacks)
        recorders = tuple(timed(f"recorder <- {pub.topic_name}", r) for r in recorders)
        return wrap(self, pub, callbacks, recorders)
    composition.IntraProcess._wrap = _wrap

    loop = sim_node.SimNode._realtime_loop

    def _loop(self):
        add = self.wake.add
        self.wake.add = lambda v: (WAKES.append((clock(), v)), add(v))[1]
        self.sim.advance_steps = timed("sim: integration (advance_steps)", self.sim.advance_steps)
        self._publish_state = timed("sim: state publish (the whole chain inside)", self._publish_state)
        THREADS["start"] = thread_cpu()
        try:
            return loop(self)
        finally:
            THREADS["end"] = thread_cpu()
    sim_node.SimNode._realtime_loop = _loop

    started = {}

    def on_gc(phase, info):
        if phase == "start":
            started[threading.get_ident()] = clock()
        else:
            EVENTS.append((started.pop(threading.get_ident(), clock()), clock(), f"gc generation {info['generation']}"))
    gc.callbacks.append(on_gc)


def thread_cpu() -> dict:
    """CPU seconds (user + system) of every thread of this process so far, by name and id."""
    tick = os.sysconf("SC_CLK_TCK")
    out = {}
    for tid in os.listdir("/proc/self/task"):
        try:
            with open(f"/proc/self/task/{tid}/comm") as f:
                name = f.read().strip()
            with open(f"/proc/self/task/{tid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        out[f"{name} ({tid})"] = (int(fields[11]) + int(fields[12])) / tick
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=3.0)
    ap.add_argument("--period", type=float, default=0.001)
    ap.add_argument("--mode", default="acd_observer_ff")
    a = ap.parse_args()
    instrument()
    launcher.dds_profile(os.environ, realtime=True)
    out = "/tmp/umm_profile_realtime"
    sc = br.scenario_with_period(a.duration, a.period, out)
    r = run_in_process(sc, a.mode, run_dir=os.path.join(out, "bag"), extra=br.with_priority(br.REALTIME_PRIORITY),
                       domain_id=79, record=True, intra_process=True)
    n = len(WAKES)
    if n == 0:
        print("no real-time period ran")
        return 1
    t_loop = WAKES[0][0]
    per = collections.defaultdict(float)
    calls = collections.Counter()
    for t0, t1, name in EVENTS:
        if t0 >= t_loop:
            per[name] += t1 - t0
            calls[name] += 1
    print(f"composed, {a.period * 1e3:g} ms, {a.mode}, {a.duration:g} s: {n} periods, "
          f"CPU {1e3 * r.cpu_time / n:.2f} ms a period (the whole process, start to end)")
    print()
    print("| what (nested: the state publish holds the chain) | us per period | calls per period |")
    print("|---|---|---|")
    for name, v in sorted(per.items(), key=lambda x: -x[1]):
        print(f"| {name} | {1e6 * v / n:.1f} | {calls[name] / n:.2f} |")
    late = [v for _t, v in WAKES]
    missed = [i for i, v in enumerate(late) if v > a.period]
    carried = sum(1 for i in missed if i >= 3 and all(late[j] > 0.3 * a.period for j in range(i - 3, i)))
    print()
    print(f"missed periods: {len(missed)} of {n} ({100.0 * len(missed) / n:.2f} %); of them {carried} after "
          f"three periods each woken > 0.3 periods late (an overrun carried on), {len(missed) - carried} "
          f"after a period on time (one long period)")
    print(f"wake-up lateness p50 / p99 / max: {1e3 * statistics.median(late):.3f} / "
          f"{1e3 * sorted(late)[int(0.99 * (n - 1))]:.3f} / {1e3 * max(late):.3f} ms")
    t0, t1 = THREADS.get("start", {}), THREADS.get("end", {})
    busy = sorted(((t1[k] - t0.get(k, 0.0), k) for k in t1 if t1[k] - t0.get(k, 0.0) >= 0.005), reverse=True)
    print(f"threads of the process by CPU during the loop ({WAKES[-1][0] - t_loop:.2f} s): "
          + ", ".join(f"{k} {v:.2f} s" for v, k in busy))
    passes = [(t1 - t0) for t0, t1, name in EVENTS if name.startswith("gc") and t0 >= t_loop]
    if passes:
        print(f"collector passes in the loop: {len(passes)}, median {1e6 * statistics.median(passes):.0f} us, "
              f"max {1e6 * max(passes):.0f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
