#!/usr/bin/env python3
"""Offline replay benchmark (umm_observer.replay): how much faster than real time a recorded
run is replayed through the observers and the detector into a new bag.

    python benchmarks/bench_replay.py [--bag bags/paper_circle_acd_observer] [--repeats 7]

The bag: ``--bag``, else ``bags/paper_circle_acd_observer`` (./run.sh records it), else a 4.2 s
lockstep run of the paper circle in mode acd_observer recorded in-process into a temporary
folder (about 20 s; run it in a private network namespace, like every ROS command here).
Each repeat replays the whole bag (read, P by stamp, observers and detector per state, the new
bag written and closed, with its inputs/ and records), in this process after one warm-up replay
(the compiled kernels loaded from numba's cache); also once with /idp/torques removed (P
computed with the idp core). Prints the medians: wall time, CPU time of this process, and the
real-time factors (s of stamps replayed / s taken). On a shared machine the CPU figure is the
fairer one (wall time includes the time other processes had the cores).
"""
from __future__ import annotations

import argparse
import os
import shutil
import statistics
import sys
import tempfile
import time

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
for pkg in ("umm_common", "umm_dynamics", "umm_scenario", "umm_observer", "umm_controller", "umm_sim",
            "umm_bringup"):
    sys.path.insert(0, os.path.join(ROOT, "src", pkg))
os.environ.setdefault("UMM_ROOT", ROOT)

from umm_bringup.bag import copy_bag  # noqa: E402
from umm_observer.replay import replay  # noqa: E402


def record_circle(tmp: str) -> str:
    """The run recorded in a child process: this one must hold no middleware threads, whose CPU
    would count in the replay's process time."""
    import subprocess
    bag = os.path.join(tmp, "circle")
    print("recording 4.2 s of the paper circle (acd_observer, lockstep, in-process, in a child) ...", flush=True)
    code = ("import sys; sys.path[:0] = sys.argv[3:]; from umm_bringup.inprocess import run_in_process; "
            "run_in_process(sys.argv[1], 'acd_observer', run_dir=sys.argv[2], executor='events', domain_id=46)")
    paths = [os.path.join(ROOT, "src", p) for p in os.listdir(os.path.join(ROOT, "src"))]
    subprocess.run([sys.executable, "-c", code, os.path.join(ROOT, "config/scenarios/paper_circle.yaml"), bag]
                   + paths, check=True)
    return bag


def measure(bag: str, out: str, repeats: int) -> dict:
    replay(bag, out, overwrite=True)                 # warm-up
    walls, cpus, duration = [], [], 0.0
    for _ in range(repeats):
        c0, w0 = time.process_time(), time.perf_counter()
        res = replay(bag, out, overwrite=True)
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
        duration = res.duration
    wall, cpu = statistics.median(walls), statistics.median(cpus)
    return {"states": res.states, "duration": duration, "wall": wall, "cpu": cpu, "p_source": res.p_source,
            "wall_min": min(walls)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bag", help="a recorded bag (default bags/paper_circle_acd_observer, else one is recorded)")
    ap.add_argument("--repeats", type=int, default=7)
    a = ap.parse_args(argv)
    tmp = tempfile.mkdtemp(prefix="bench_replay_")
    try:
        bag = a.bag or os.path.join(ROOT, "bags", "paper_circle_acd_observer")
        if not os.path.isdir(bag):
            bag = record_circle(tmp)
        bare = os.path.join(tmp, "no_idp")
        copy_bag(bag, bare, exclude=("/idp/torques",))
        rows = [("recorded /idp/torques", measure(bag, os.path.join(tmp, "out"), a.repeats)),
                ("P computed (idp core)", measure(bare, os.path.join(tmp, "out2"), a.repeats))]
        print(f"\nreplay of {bag}, median of {a.repeats} (load average {os.getloadavg()[0]:.1f} on "
              f"{os.cpu_count()} cores)\n")
        print("| P | states | stamps, s | wall, s (min) | CPU, s | real-time factor, wall | real-time factor, CPU |")
        print("|---|---|---|---|---|---|---|")
        for name, r in rows:
            print(f"| {name} | {r['states']} | {r['duration']:.3f} | {r['wall']:.3f} ({r['wall_min']:.3f}) | "
                  f"{r['cpu']:.3f} | {r['duration'] / r['wall']:.1f}x | {r['duration'] / r['cpu']:.1f}x |")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
