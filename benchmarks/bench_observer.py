"""Closed-loop accuracy table of the paper's two scenarios, every controller mode, plus the
observer's NRMS error and the detector's latency/false alarms (no ROS).

    python benchmarks/bench_observer.py [--modes pid,acd,...] [--scenarios sine,circle]

The loop is src/umm_controller/test/closed_loop.py on umm_sim's Simulation (the plant
sim_node runs), without ROS. Takes ~10 s per run on one core.
"""
import argparse
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
for p in ("src/umm_dynamics", "src/umm_observer", "src/umm_controller", "src/umm_sim", "src/umm_controller/test"):
    sys.path.insert(0, os.path.join(ROOT, p))

import closed_loop as cl  # noqa: E402
from umm_dynamics import load_drives  # noqa: E402
from umm_observer.observer import DetectorParams, FaultDetector  # noqa: E402


def detection(res, drives, t_fault=2.0):
    det = FaultDetector(drives, DetectorParams())
    false_alarms = np.zeros(drives.n, dtype=int)
    first = np.full(drives.n, np.nan)
    prev = np.zeros(drives.n, dtype=int)
    for t, D, a in zip(res["t"], res["D_hat"], res["alpha_dot"]):
        lv = det.update(t, D, a)
        new = (lv > 0) & (prev == 0)
        false_alarms += new & (t < t_fault)
        first[new & (t >= t_fault) & np.isnan(first)] = t
        prev = lv
    return false_alarms, 1e3 * (first - t_fault)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--modes", default="pid,acd,acd_observer,acd_observer_ff")
    ap.add_argument("--scenarios", default="sine,circle")
    args = ap.parse_args()
    print("| scenario | mode | max tool error after 0.5 s (mm) | RMS (mm) | observer NRMS after 50 ms per joint "
          "| false alarms before 2 s | detection latency after 2 s (ms) |")
    print("|---|---|---|---|---|---|---|")
    for name in args.scenarios.split(","):
        f = os.path.join(ROOT, f"config/scenarios/paper_{name}.yaml")
        drives = load_drives(os.path.join(ROOT, "config/paper_drives.yaml"), ["joint1", "joint2", "joint3"])
        for mode in args.modes.split(","):
            r = cl.run(f, mode)
            s = cl.summary(r)
            nrms = cl.observer_nrms(r)
            fa, lat = detection(r, drives)
            print(f"| {name} | {mode} | {s['max_mm']:.2f} | {s['rms_mm']:.2f} | "
                  f"{', '.join(f'{100 * x:.1f} %' for x in nrms)} | {', '.join(map(str, fa))} | "
                  f"{', '.join(f'{x:.0f}' for x in lat)} |", flush=True)


if __name__ == "__main__":
    main()
