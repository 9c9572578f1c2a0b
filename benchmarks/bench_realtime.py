"""Real-time closed loop: the paper circle against a plant integrated on the wall clock.

    python benchmarks/bench_realtime.py [--duration 2.0] [--periods 1,2,4] [--mode acd_observer_ff]
                                        [--in-process] [--no-record] [--no-intra-process] [--priority 50]
                                        [--idle-poll off|on|both] [--repeats N] [--deployments "real time, composed"]

Default: through the launcher, recorder included, for each control period: lockstep (the
deterministic reference, separate processes), real time in separate processes (``--realtime``),
real time composed (``--realtime --composed``: every node, the recorder too, in one process,
intra-process delivery) and real time with the simulator in its own process and the rest
composed (``--composed`` with every node but sim_node: the drives apart, as real drives are).
By default, the first three (``--deployments`` picks). Per run: the tool error (max / RMS over t >= 0.5 s,
from the bag's ground truth), the observers' worst NRMS error (umm_bringup.report), the
state-to-command latency the simulator measured (p50 / p99 / p99.9 / max), missed periods, and
the host's steal over the run (umm_common.timing.cpu_steal: CPU time the hypervisor gave to
others while this VM had work, which nothing inside the VM gets back).

``--in-process``: the composed nodes and the recorder in this very process (umm_bringup.inprocess),
which also gives the CPU time of the process per control period (from the simulation's start
to its end). Measured, not asserted: run it on your machine.
"""
from __future__ import annotations

import argparse
import os
from contextlib import nullcontext

import yaml

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
os.environ.setdefault("UMM_ROOT", ROOT)

from umm_bringup import launcher, report  # noqa: E402
from umm_bringup.inprocess import run_in_process, short_scenario  # noqa: E402
from umm_bringup.registry import REALTIME_OVERRIDES, REALTIME_PRIORITIES, REALTIME_PRIORITY  # noqa: E402
from umm_common.timing import cpu_steal, idle_polling, steal_share  # noqa: E402

REALTIME = list(REALTIME_OVERRIDES)
DEFAULT_DEPLOYMENTS = ("lockstep, processes", "real time, processes", "real time, composed")
#: every node but the simulator in one process (the drives apart, as real drives are)
STACK = "recorder_node,reference_node,idp_node,observer_node,controller_node"


def with_priority(priority: int) -> list:
    """The real-time overrides with the simulator's ``realtime_priority`` moved to ``priority``
    and the others as far below it as in REALTIME_PRIORITIES (0: normal scheduling for all)."""
    return [o for o in REALTIME if ":realtime_priority:=" not in o] + [
        f"{n}:realtime_priority:={max(0, priority - (REALTIME_PRIORITY - p)) if priority > 0 else 0}"
        for n, p in REALTIME_PRIORITIES.items()]


def scenario_with_period(duration: float, period: float, out_dir: str) -> str:
    path = short_scenario(os.path.join(ROOT, "config/scenarios/paper_circle.yaml"), duration, out_dir)
    with open(path, encoding="utf-8") as f:
        data = yaml.safe_load(f)
    data["control_period"] = period
    out = os.path.join(out_dir, f"circle_{period * 1e3:g}ms.yaml")
    with open(out, "w", encoding="utf-8") as f:
        yaml.safe_dump(data, f, sort_keys=False)
    return out


def summary_values(line: str) -> dict:
    out = {}
    for tok in line.split():
        if "=" in tok:
            k, v = tok.split("=", 1)
            out[k] = v.rstrip("ms").rstrip("m") if k.startswith("latency") else v
    return out


def run_stats(bag: str) -> tuple:
    run = report.read_bag(bag)
    run.path = "circle"
    e = report.error_stats(run)
    obs = report.observer_stats(run)
    nrms = float(max(obs["nrms"])) if obs is not None else float("nan")
    return e["max_mm"], e["rms_mm"], 100.0 * nrms


def via_launcher(a, periods) -> list:
    rows = []
    out = "/tmp/umm_bench_realtime"
    for _k, ms, poll in runs(a, periods):
        sc = scenario_with_period(a.duration, ms * 1e-3, out)
        for label, realtime, composed in (("lockstep, processes", False, False),
                                          ("real time, processes", True, False),
                                          ("real time, composed", True, True),
                                          ("real time, stack composed, simulator apart", True, STACK)):
            if label not in (a.deployments or DEFAULT_DEPLOYMENTS):
                continue
            kind = 's' if composed is STACK else 'c' if composed else 'p'
            name = f"bench_{'rt' if realtime else 'ls'}_{kind}_{ms:g}ms"
            before = cpu_steal()
            res = launcher.run(sc, a.mode, run_name=name, bags_dir=os.path.join(out, "bags"), overwrite=True,
                               progress=False, realtime=realtime, composed=composed, idle_poll=poll,
                               extra=with_priority(a.priority) + a.param if realtime else None)
            steal = steal_share(before, cpu_steal())
            emax, erms, nrms = run_stats(res.bag)
            s = summary_values(res.sim_summary)
            steps = int(s.get("steps", 0))
            missed = int(s.get("missed_periods", 0))
            lat = (f"{s['latency_p50']} / {s['latency_p99']} / {s['latency_p99.9']} / {s['latency_max']}"
                   if realtime else "-")
            rows.append(f"| {ms:g} ms | {label} | {'on' if poll else 'off'} | {emax:.2f} / {erms:.2f} | {nrms:.1f} % | "
                        f"{lat} | "
                        + (f"{100.0 * missed / max(steps, 1):.1f} % |" if realtime else "- |")
                        + f" {steal:.1f} |")
            print(rows[-1], flush=True)
    return ["| period | timing, deployment | idle polling | tool error max / RMS, mm | worst observer NRMS | "
            "latency p50 / p99 / p99.9 / max, ms | missed periods | host steal, % |",
            "|---|---|---|---|---|---|---|---|"] + rows


def runs(a, periods):
    """(index, period ms, idle polling) of every run: each period, the idle-polling settings
    alternated within it, the whole repeated ``--repeats`` times (the VM's speed drifts)."""
    polls = {"off": (False,), "on": (True,), "both": (False, True)}[a.idle_poll]
    k = 0
    for _r in range(a.repeats):
        for ms in periods:
            for poll in polls:
                yield k, ms, poll
                k += 1


def in_process(a, periods) -> list:
    launcher.dds_profile(os.environ, realtime=True)  # as the launcher's real-time runs (before rclpy starts)
    rows = []
    out = "/tmp/umm_bench_realtime"
    for k, ms, poll in runs(a, periods):
        sc = scenario_with_period(a.duration, ms * 1e-3, out)
        kept = {}
        before = cpu_steal()
        with idle_polling() if poll else nullcontext():
            r = run_in_process(sc, a.mode, run_dir=os.path.join(out, f"bag_{ms:g}ms"),
                               extra=with_priority(a.priority) + a.param,
                               domain_id=60 + k, record=not a.no_record, intra_process=not a.no_intra_process,
                               keep=lambda nodes: kept.update(sim=nodes["sim_node"].counters(),
                                                              ctl=nodes["controller_node"].statuses()))
        steal = steal_share(before, cpu_steal())
        s = kept["sim"]
        ctl = {v.key: v.value for v in kept["ctl"][0].values}
        steps = s["steps"]
        emax, erms, nrms = run_stats(r.bag) if r.bag else (float("nan"),) * 3
        rows.append(f"| {ms:g} ms | {'on' if poll else 'off'} | {emax:.2f} / {erms:.2f} | {nrms:.1f} % | "
                    f"{s['latency_p50_ms']} / "
                    f"{s['latency_p99_ms']} / {s['latency_p99.9_ms']} / {s['latency_max_ms']} | "
                    f"{100.0 * s['missed_periods'] / max(steps, 1):.1f} % | {1e3 * r.cpu_time / steps:.2f} | "
                    f"{ctl.get('lead_p50_ms', '-')} / {ctl.get('lead_p99_ms', '-')} | {steal:.1f} |")
        print(rows[-1], flush=True)
    return ["| period | idle polling | tool error max / RMS, mm | worst observer NRMS | latency p50 / p99 / p99.9 / "
            "max, ms (last 1000 periods) | missed periods | CPU per period, ms | controller lead p50 / p99, ms | "
            "host steal, % |",
            "|---|---|---|---|---|---|---|---|---|"] + rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--periods", default="1,2,4", help="control periods, ms")
    ap.add_argument("--mode", default="acd_observer_ff")
    ap.add_argument("--in-process", action="store_true", help="composed in this process (CPU time measured)")
    ap.add_argument("--no-record", action="store_true", help="--in-process without the recorder")
    ap.add_argument("--priority", type=int, default=REALTIME_PRIORITY,
                    help="realtime_priority of the simulator's process, the others below it as in --realtime "
                         "(SCHED_FIFO; 0: normal scheduling)")
    ap.add_argument("-p", "--param", action="append", default=[],
                    help="node:key:=value for the real-time runs, as the launcher's -p (repeatable)")
    ap.add_argument("--no-intra-process", action="store_true", help="--in-process: every delivery through Fast DDS")
    ap.add_argument("--idle-poll", choices=("off", "on", "both"), default="off",
                    help="no CPU halts during the runs (umm_common.timing.idle_polling); both: alternated")
    ap.add_argument("--repeats", type=int, default=1, help="every run this many times, alternated")
    ap.add_argument("--deployments", default="",
                    help="through the launcher, only these, separated by ';' ('real time, composed;...')")
    a = ap.parse_args()
    a.deployments = [d.strip() for d in a.deployments.split(";") if d.strip()]
    periods = [float(x) for x in a.periods.split(",")]
    if a.in_process:
        head = (f"real time, composed in one process ({'no recorder' if a.no_record else 'recorder in the process'}, "
                f"{'Fast DDS between the nodes' if a.no_intra_process else 'intra-process delivery'})")
        lines = in_process(a, periods)
    else:
        head = "through the launcher, recorder included (composed: in the nodes' process)"
        lines = via_launcher(a, periods)
    print(f"\n{a.mode}, paper circle {a.duration:g} s, {head}")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
