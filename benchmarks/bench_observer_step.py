#!/usr/bin/env python3
"""Cost of one ObserverBank.step per configuration (observer_node's per-state maths, no ROS),
and of observer_node's whole per-state path (the idp/torques and joint_states callbacks, real
time, in process, publishers without subscribers) when rclpy is importable. Prints a Markdown
table, median over repeated batches (us per state).

    python benchmarks/bench_observer_step.py [--steps 3000] [--repeats 5] [--no-node]
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import numpy as np

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
for pkg in ("umm_common", "umm_dynamics", "umm_observer"):
    sys.path.insert(0, os.path.join(ROOT, "src", pkg))
os.chdir(ROOT)
from umm_dynamics import load_drives  # noqa: E402
from umm_observer.observer import ObserverBank, ObserverParams, diagnosis_params  # noqa: E402

#: (row, ObserverBank keyword arguments, drive commands given)
CONFIGS = (
    ("ObserverBank: angle diagnosis (default)", {}, False),
    ("ObserverBank: angle diagnosis, drive commands", {"use_drive_commands": True}, True),
    ("ObserverBank: sliding_mode diagnosis", {"diagnosis_observer": "sliding_mode"}, False),
)


def states(drives, steps: int, seed: int = 0):
    """Seeded noisy states 1 ms apart: (stamp ns, alpha', km I, P, alpha, command)."""
    rng = np.random.default_rng(seed)
    n, out, alpha = drives.n, [], np.zeros(drives.n)
    for k in range(steps):
        t = k * 1e-3
        speed = 150.0 * np.sin(2 * np.pi * 1.3 * t + np.arange(n)) + rng.normal(0, 0.3, n)
        alpha = alpha + speed * 1e-3
        torque = drives.kv * speed + drives.coulomb(speed) + rng.normal(0, 0.008, n)
        P = 3.0 * np.sin(2 * np.pi * 0.7 * t + np.arange(n)) + rng.normal(0, 0.05, n)
        out.append((k * 1_000_000, speed, torque, P, alpha.copy(), rng.normal(0, 3.0, n)))
    return out


def bank_rows(drives, data, repeats: int):
    obs = ObserverParams()
    for name, kwargs, with_cmd in CONFIGS:
        per_step = []
        for r in range(repeats + 1):
            bank = ObserverBank(drives, obs, diagnosis_params(obs), **kwargs)
            t0 = time.perf_counter()
            for stamp, speed, torque, P, alpha, cmd in data:
                bank.step(stamp, speed, torque, P, alpha, cmd if with_cmd else None)
            if r:                      # the first batch loads the kernels
                per_step.append((time.perf_counter() - t0) / len(data) * 1e6)
        yield name, statistics.median(per_step)


def node_rows(drives, data, repeats: int):
    """observer_node (timing realtime, joint_states, drive commands on: the composed loop's
    set-up without a commander) through its callbacks, called directly."""
    import rclpy
    from rclpy.parameter import Parameter
    from umm_common import messages
    from umm_observer.observer_node import ObserverNode
    names = list(drives.joint_names)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=77)
    try:
        node = ObserverNode(context=ctx, parameter_overrides=[Parameter("timing", value="realtime")])
        per_step, span = [], len(data) * 1_000_000
        for r in range(repeats + 1):    # one run on: each batch's stamps follow the previous one's
            msgs = [(messages.arrays_to_joint_state(r * span + s, names, effort=P),
                     messages.arrays_to_joint_state(r * span + s, names, alpha / drives.ip, speed / drives.ip,
                                                    torque * drives.ip))
                    for s, speed, torque, P, alpha, _ in data]
            t0 = time.perf_counter()
            for torques, state in msgs:
                node._on_torques(torques)
                node._on_joint_state(state)
            if r:
                per_step.append((time.perf_counter() - t0) / len(msgs) * 1e6)
        assert node.published == (repeats + 1) * len(data), node.published
        node.destroy_node()
        yield "observer_node: idp/torques + joint_states callbacks (realtime)", statistics.median(per_step)
    finally:
        rclpy.shutdown(context=ctx)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--no-node", action="store_true", help="skip the observer_node row")
    a = ap.parse_args()
    drives = load_drives("config/paper_drives.yaml")
    data = states(drives, a.steps)
    print("| path | us per state (median of batches) |\n|---|---|")
    rows = [bank_rows(drives, data, a.repeats)]
    if not a.no_node:
        try:
            import rclpy  # noqa: F401
            rows.append(node_rows(drives, data, a.repeats))
        except ImportError:
            print("(rclpy not importable: no observer_node row)", file=sys.stderr)
    for gen in rows:
        for name, us in gen:
            print(f"| {name} | {us:.1f} |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
