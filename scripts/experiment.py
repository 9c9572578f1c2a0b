#!/usr/bin/env python3
"""The paper's experiment (section 6) end to end: both paths x every mode, each run launched
through the launcher in lockstep and recorded to bags/<path>_<mode>/, then the report from the
bags only (report/README.md + PNG figures). Run by ./run.sh (command one), after scripts/setup.sh.
The lockstep runs are composed (every node its own rclpy Node, all in one process) unless
--lockstep-deployment processes: lockstep is deterministic, and the deployment check repeats
one run (CHECK_RUN) in the other deployment and compares every per-step topic bit for bit.

    python scripts/experiment.py [--modes pid,acd,...] [--paths sine,circle] [--duration S]
                                 [--lockstep-deployment composed|processes] [--no-deployment-check]
                                 [--executor events|single] [--in-process] [--report-only]
                                 [--realtime-period S] [--no-realtime] [--no-sweep]
                                 [--no-study] [--study-workers N] [--dask | --scheduler tcp://HOST:PORT]

After the lockstep runs, real-time runs of both paths in acd_observer and acd_observer_ff
(REALTIME_MODES): the plant on the wall clock, composed (launcher --realtime --composed: every
node, the recorder too, its own rclpy Node in one process, intra-process delivery), at
--realtime-period (default 1 ms, the paper's); then the period sweep of the circle in acd_observer_ff
(SWEEP_PERIODS: lockstep, real time in separate processes, real time composed).
The report puts them beside the lockstep runs. Last, the robustness study (umm_bringup.study: the
circle in both observer modes with one axis at a time off the paper's scenario, lockstep, each
point in its own process with a private rclpy Context and ROS domain, through a local process
pool or, --dask / --scheduler, Dask distributed): its table and figure go into the report and the
README's "Robustness" section.

Every process is started with its own entry point as `ros2 run <pkg> <exe> --ros-args ...` (or
exactly as ros2run would, without ros2cli): each node's, or umm_bringup's composed_nodes.
--executor picks the executor the nodes spin
(UMM_EXECUTOR: rclpy's EventsExecutor by default, ~2.7x faster than the SingleThreadedExecutor,
benchmarks/bench_loop.py). --in-process puts all nodes in one process.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
os.environ.setdefault("UMM_ROOT", ROOT)

from umm_bringup import launcher, report, study  # noqa: E402
from umm_bringup.inprocess import run_in_process, short_scenario  # noqa: E402
from umm_common.config import ConfigError  # noqa: E402

from umm_common.modes import MODES, OBSERVER_MODES as REALTIME_MODES  # noqa: E402

SCENARIOS = {"sine": "config/scenarios/paper_sine.yaml", "circle": "config/scenarios/paper_circle.yaml"}
SWEEP_PERIODS = (0.001, 0.002, 0.004)
#: (timing, deployment) of the sweep: (realtime, composed)
SWEEP = (("lockstep", False, False), ("realtime", True, False), ("realtime", True, True))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--paths", default="sine,circle")
    ap.add_argument("--modes", default=",".join(MODES))
    ap.add_argument("--duration", type=float, help="shorter runs (s of sim time), for a quick look")
    ap.add_argument("--executor", choices=("events", "single"), default="events")
    ap.add_argument("--in-process", action="store_true", help="all nodes in one process (EventsExecutor)")
    ap.add_argument("--bags", default=os.path.join(ROOT, "bags"))
    ap.add_argument("--out", default=os.path.join(ROOT, "report"))
    ap.add_argument("--report-only", action="store_true", help="only rebuild the report from existing bags")
    ap.add_argument("--realtime-period", type=float, default=0.001, help="control period of the real-time runs, s")
    ap.add_argument("--no-realtime", action="store_true", help="only the lockstep runs")
    ap.add_argument("--no-sweep", action="store_true", help="without the period sweep")
    ap.add_argument("--no-study", action="store_true", help="without the robustness study")
    ap.add_argument("--lockstep-deployment", choices=("composed", "processes"), default="composed",
                    help="the paper's lockstep runs composed (one process; default) or in separate processes; "
                         "the numbers are the same (checked: --no-deployment-check skips it)")
    ap.add_argument("--no-deployment-check", action="store_true",
                    help="without the repeat of one lockstep run in the other deployment")
    ap.add_argument("--lockstep-workers", type=int, default=1,
                    help="lockstep runs of the paper's experiment side by side (separate processes each; "
                         "more than 1 starves the recorders on 2 cores: the bags lose /drive_commands)")
    ap.add_argument("--study-workers", type=int, default=2, help="worker processes of the robustness study")
    ap.add_argument("--dask", action="store_true", help="the study's points on a dask.distributed LocalCluster")
    ap.add_argument("--scheduler", help="the study's points on the Dask cluster at this address (tcp://HOST:PORT)")
    ap.add_argument("--no-interfaces", action="store_true",
                    help="without the lockstep runs in the current and effort command interfaces")
    a = ap.parse_args(argv)
    paths = [p for p in a.paths.split(",") if p]
    modes = [m for m in a.modes.split(",") if m]
    runs = [(p, m) for p in paths for m in modes]
    bags, notes, check = [], [], None
    try:
        study_points = [] if a.no_study else plan_study(a, paths, modes)
    except ConfigError as exc:
        print(f"experiment: {exc} (nothing started)", file=sys.stderr)
        return 2
    t_all = time.monotonic()
    os.chdir(ROOT)
    os.environ["UMM_EXECUTOR"] = a.executor      # inherited by every node process
    def lockstep_run(item):
        i, (p, m) = item
        scenario = os.path.join(ROOT, SCENARIOS[p])
        name = f"paper_{p}_{m}"
        if a.duration:
            scenario = short_scenario(scenario, a.duration, os.path.join(a.bags, "scenarios"))
        print(f"[experiment] run {i}/{len(runs)}: {p} path, mode {m} "
              f"({time.monotonic() - t_all:.0f} s so far)", flush=True)
        t0 = time.monotonic()
        if a.in_process:
            res = run_in_process(scenario, m, run_dir=os.path.join(a.bags, name), executor=a.executor)
            wall, rtf = time.monotonic() - t0, res.real_time_factor
        else:
            res = launcher.run(scenario, m, run_name=name, bags_dir=a.bags, overwrite=True,
                               progress=a.lockstep_workers == 1, composed=a.lockstep_deployment == "composed")
            wall, rtf = res.wall_time, _rtf(res.sim_summary)
        how = "" if a.in_process else f" ({a.lockstep_deployment})"
        return f"| {p} | {m}{how} | {wall:.1f} | {rtf if rtf is not None else float('nan'):.2f} |"

    if a.report_only:
        bags += [os.path.join(a.bags, f"paper_{p}_{m}") for p, m in runs]
        if not a.in_process and not a.no_deployment_check:
            check = deployment_check(a, runs, notes, t_all)
    else:
        # lockstep is deterministic: runs side by side (each its own ROS domain) give the same numbers
        from concurrent.futures import ThreadPoolExecutor
        workers = 1 if a.in_process else a.lockstep_workers
        try:
            with ThreadPoolExecutor(max_workers=workers) as pool:
                notes += list(pool.map(lockstep_run, enumerate(runs, 1)))
        except ConfigError as exc:
            print(f"experiment: {exc} (nothing started)", file=sys.stderr)
            return 2
        except launcher.LaunchError as exc:
            print(exc.report(), file=sys.stderr)
            return exc.code
        bags += [os.path.join(a.bags, f"paper_{p}_{m}") for p, m in runs]
        if not a.in_process and not a.no_deployment_check:
            check = deployment_check(a, runs, notes, t_all)
    more = []        # (name, path, mode, period, realtime, composed)
    lockstep_sweep = []   # (name, period): the sweep's lockstep points
    if not a.no_realtime:
        more += [(f"realtime_{p}_{m}", p, m, a.realtime_period, True, True)
                 for p in paths for m in modes if m in REALTIME_MODES]
    if not a.no_sweep and "circle" in paths and "acd_observer_ff" in modes:
        for period in SWEEP_PERIODS:
            for timing, realtime, composed in SWEEP:
                name = f"sweep_{timing}_{'composed' if composed else 'processes'}_{1e3 * period:g}ms"
                if not realtime and period == 0.001:
                    continue                 # the main lockstep run is that point
                if not realtime:             # lockstep: with the interface runs, one process each
                    lockstep_sweep.append((f"sweep_lockstep_{1e3 * period:g}ms", period))
                    continue
                if realtime and composed and period == a.realtime_period and not a.no_realtime:
                    continue                 # the real-time run above is that point
                more.append((name, "circle", "acd_observer_ff", period, realtime, composed))
    for i, (name, p, m, period, realtime, composed) in enumerate(more, 1):
        bag = os.path.join(a.bags, name)
        bags.append(bag)
        if a.report_only:
            continue
        how = f"{'real time' if realtime else 'lockstep'}, {'composed' if composed else 'processes'}"
        print(f"[experiment] run {i}/{len(more)} of the real-time set: {p} path, mode {m}, {how}, "
              f"{1e3 * period:g} ms ({time.monotonic() - t_all:.0f} s so far)", flush=True)
        scenario = realtime_scenario(os.path.join(ROOT, SCENARIOS[p]), period, a.duration,
                                     os.path.join(a.bags, "scenarios"))
        try:
            res = launcher.run(scenario, m, run_name=name, bags_dir=a.bags, overwrite=True, progress=False,
                               realtime=realtime, composed=composed)
        except launcher.LaunchError as exc:      # one failed point names itself; the rest go on
            print(exc.report(), file=sys.stderr)
            bags.remove(bag)
            continue
        notes.append(f"| {p} | {m} ({how}, {1e3 * period:g} ms) | {res.wall_time:.1f} | "
                     f"{_rtf(res.sim_summary) or float('nan'):.2f} |")
    if not a.no_interfaces or lockstep_sweep:
        bags += interface_runs([] if a.no_interfaces else paths, modes, a, notes, t_all, lockstep_sweep)
    robustness = run_study(a, study_points, notes) if study_points else None
    print(f"[experiment] {len(bags)} bags; writing the report to {a.out}", flush=True)
    extra = []
    if notes:
        layout = ("one process" if a.in_process else
                  f"the paper's lockstep runs {a.lockstep_deployment} ({a.executor} executor)")
        extra = ["## Run times", "", f"Layout: {layout}; whole experiment {time.monotonic() - t_all:.0f} s.", "",
                 "| path | mode | wall s (start to stop) | loop real-time factor |", "|---|---|---|---|"] + notes + [""]
    if check:
        extra += ["## Deployment check", ""] + check[0] + [""]
    if robustness and robustness[0]:
        extra += ["## Robustness", ""] + robustness[0] + [""]
        if robustness[1]:
            extra += [f"![robustness.png]({os.path.relpath(robustness[1], a.out)})", ""]
    runs, pics = report.write_report(bags, a.out, extra)
    full = set(paths) == set(SCENARIOS) and set(modes) == set(MODES) and not a.duration
    if full:
        update_readme(os.path.join(ROOT, "README.md"), runs, pics, os.path.join(ROOT, "docs", "figures"))
    if full and robustness and robustness[2]:
        update_readme_robustness(os.path.join(ROOT, "README.md"), robustness[0], robustness[1],
                                 os.path.join(ROOT, "docs", "figures"))
    print(f"[experiment] done in {time.monotonic() - t_all:.0f} s: {os.path.join(a.out, 'README.md')}")
    if check and not check[1]:
        print("experiment: the deployment check failed: lockstep separate processes and composed differ "
              f"(report: {os.path.join(a.out, 'README.md')}, 'Deployment check')", file=sys.stderr)
        return 1
    return 0


#: the run of the paper's experiment that the deployment check repeats in the other deployment
CHECK_RUN = ("circle", "acd_observer_ff")


def _deployment(bag: str) -> str | None:
    """'composed' or 'processes': how the run of ``bag`` was deployed (its launch.yaml)."""
    how = report.launch_record(bag).get("deployment")
    if how is None:
        return None
    return "composed" if str(how).startswith("composed") else "processes"


def deployment_check(a, runs, notes, t_all):
    """Lockstep is deterministic whatever the deployment, so the paper's runs go the cheaper way
    (--lockstep-deployment, composed by default: one process, ~3x the real-time factor). This
    checks the claim on every run of the experiment: CHECK_RUN again in the other deployment,
    every per-step topic compared message by message (report.compare_bags). Returns (markdown
    lines, identical), or None when CHECK_RUN is not among the runs (--report-only: when its
    two bags are not there)."""
    from umm_bringup.report import compare_bags
    if CHECK_RUN not in runs:
        return None
    p, m = CHECK_RUN
    main_bag = os.path.join(a.bags, f"paper_{p}_{m}")
    mine = (_deployment(main_bag) or a.lockstep_deployment) if a.report_only else a.lockstep_deployment
    other = "processes" if mine == "composed" else "composed"
    name = f"check_{p}_{m}_{other}"
    scenario = os.path.join(ROOT, SCENARIOS[p])
    if a.duration:
        scenario = short_scenario(scenario, a.duration, os.path.join(a.bags, "scenarios"))
    head = f"The paper's lockstep runs above ran {mine}; {p} {m} ran again in {other} (bags/{name})"
    if a.report_only:
        if not os.path.isdir(os.path.join(a.bags, name)):
            return None
    else:
        print(f"[experiment] deployment check: {p} path, mode {m}, lockstep in {other} "
              f"({time.monotonic() - t_all:.0f} s so far)", flush=True)
        try:
            res = launcher.run(scenario, m, run_name=name, bags_dir=a.bags, overwrite=True, progress=False,
                               composed=other == "composed")
        except launcher.LaunchError as exc:
            print(exc.report(), file=sys.stderr)
            return [f"{head}: **the run failed** ({exc}), nothing compared."], False
        notes.append(f"| {p} | {m} ({other}: deployment check) | {res.wall_time:.1f} | "
                     f"{_rtf(res.sim_summary) or float('nan'):.2f} |")
    try:
        got = compare_bags(main_bag, os.path.join(a.bags, name))
    except Exception as exc:                 # a bag that cannot be read: said, the report goes on
        return [f"{head}: **the bags could not be compared** ({type(exc).__name__}: {exc})."], False
    same = all(first is None and na == nb and na > 0 for na, nb, first in got.values())
    lines = [f"{head} and every per-step topic compared message by message "
             f"(stamps, names, values, bit for bit): **{'identical' if same else 'DIFFERENT'}**.", "",
             f"| topic | messages ({mine} / {other}) | first differing message |",
             "|---|---|---|"]
    lines += [f"| {t} | {na} / {nb} | {'-' if first is None else first} |" for t, (na, nb, first) in got.items()]
    print(f"[experiment] deployment check: {'identical' if same else 'DIFFERENT'}", flush=True)
    return lines, same


def plan_study(a, paths, modes):
    """The robustness study's points on the experiment's paths and modes that it covers
    (study.STUDY_PATHS, STUDY_MODES), planned and checked before any run starts: [] when none is
    left; ConfigError for a bad command line (workers, an executor that is not installed)."""
    s_paths = [p for p in study.STUDY_PATHS if p in paths]
    s_modes = [m for m in study.STUDY_MODES if m in modes]
    if not s_paths or not s_modes:
        print("[experiment] robustness study: none of its paths/modes selected; skipped", flush=True)
        return []
    if a.study_workers < 1:
        raise ConfigError("command line", "--study-workers", f"must be >= 1, got {a.study_workers}")
    if a.dask or a.scheduler:
        study.dask_client_api()
    duration = min(a.duration, study.STUDY_DURATION) if a.duration else study.STUDY_DURATION
    return study.plan(s_paths, s_modes, duration=duration, bags=os.path.join(a.bags, "study"), root=ROOT)


def run_study(a, points, notes):
    """The planned study into <out>/robustness.*; returns (markdown lines, figure, whether it is
    the default study, the one the README shows). Failed points are in the table; the rest is
    written."""
    t0 = time.monotonic()
    how = f"Dask at {a.scheduler}" if a.scheduler else ("a Dask LocalCluster" if a.dask else "a process pool")
    print(f"[experiment] robustness study: {len(points)} points planned, through {how} of {a.study_workers} workers",
          flush=True)
    results, skipped = study.study(points, a.study_workers, a.dask, a.scheduler, report_only=a.report_only)
    wall = time.monotonic() - t0
    lines, png = study.write(results, skipped, a.out, None if a.report_only else wall)
    failed = sum(1 for r in results if r.get("error"))
    if not a.report_only:
        notes.append(f"| {', '.join(sorted({p.path for p in points}))} | robustness study ({len(results)} points, "
                     f"{how}, {a.study_workers} workers{f', {failed} failed' if failed else ''}) | {wall:.1f} | - |")
    default = ({p.path for p in points} == set(study.STUDY_PATHS) and {p.mode for p in points} == set(study.STUDY_MODES)
               and not a.duration)
    return lines, png, default


def update_readme_robustness(readme: str, lines: list, png: str | None, fig_dir: str) -> None:
    """Replace the README's robustness section (between its markers) with the study's table and
    copy its figure to docs/figures/ (generated, never typed)."""
    import shutil

    def body():
        out = ["## Robustness", ""] + lines
        if png:
            os.makedirs(fig_dir, exist_ok=True)
            shutil.copy2(png, os.path.join(fig_dir, os.path.basename(png)))
            out += [f"![{os.path.basename(png)}]({os.path.relpath(fig_dir, os.path.dirname(readme))}/"
                    f"{os.path.basename(png)})", ""]
        return out
    if replace_section(readme, "robustness", body):
        print("[experiment] README robustness section and its figure updated", flush=True)


def replace_section(readme: str, marker: str, body) -> bool:
    """Replace what stands between the README's ``<!-- MARKER:begin -->`` and
    ``<!-- MARKER:end -->`` with the lines ``body()`` makes (called only when the markers are
    there); False, with a message, without them."""
    begin, end = f"<!-- {marker}:begin -->", f"<!-- {marker}:end -->"
    with open(readme, encoding="utf-8") as f:
        text = f.read()
    if begin not in text or end not in text:
        print(f"[experiment] {readme} has no {marker} markers; not updated", flush=True)
        return False
    i, j = text.index(begin) + len(begin), text.index(end)
    with open(readme, "w", encoding="utf-8") as f:
        f.write(text[:i] + "\n" + "\n".join(body()) + "\n" + text[j:])
    return True


#: the command interfaces besides the paper's voltage (docs/controller.md), run in lockstep
INTERFACES = ("current", "effort")


def interface_runs(paths, modes, a, notes, t_all, lockstep_sweep=()) -> list:
    """Every (path, mode) in the current and effort command interfaces (an amplifier in current
    mode: controller and simulator alike), lockstep, each run all nodes in one process, through
    the robustness study's executor (umm_bringup.study.run_points: --study-workers processes,
    or the Dask cluster; each run its own ROS domain). Lockstep is deterministic, so the
    deployment does not change the numbers. A run that fails names itself; the rest go on.
    The period sweep's lockstep points (``lockstep_sweep``: (name, period), the circle in
    acd_observer_ff) go through the same executor. Returns the bags."""
    points = [study.Point(name=f"iface_{i}_{p}_{m}", path=p, mode=m, axis="command_interface", value=i,
                          overrides={"controller_node:command_interface": i, "sim_node:command_interface": i,
                                     "observer_node:command_interface": i},
                          duration=a.duration, bags=a.bags, root=ROOT)
              for i in INTERFACES for p in paths for m in modes]
    points += [study.Point(name=name, path="circle", mode="acd_observer_ff", axis="control_period", value=period,
                           overrides={"control_period": period}, duration=a.duration, bags=a.bags, root=ROOT)
               for name, period in lockstep_sweep]
    bags = [os.path.join(a.bags, pt.name) for pt in points]
    if a.report_only:
        return bags
    print(f"[experiment] {len(points)} lockstep runs (command interfaces, period sweep), {a.study_workers} at a time "
          f"({time.monotonic() - t_all:.0f} s so far)", flush=True)
    t0 = time.monotonic()
    results = study.run_points(points, a.study_workers, a.dask, a.scheduler)
    failed = [r for r in results if r.get("error")]
    for r in failed:
        print(f"[experiment] {r['error']}", file=sys.stderr, flush=True)
    notes.append(f"| {', '.join(sorted({pt.path for pt in points}))} | {len(points)} lockstep runs: command "
                 f"interfaces, period sweep (one process each, {a.study_workers} at a time) | "
                 f"{time.monotonic() - t0:.1f} | - |")
    return [b for b, r in zip(bags, results) if not r.get("error")]


def realtime_scenario(scenario: str, period: float, duration: float | None, out_dir: str) -> str:
    """A copy of a scenario at another control period (and duration), files made absolute."""
    import yaml
    from umm_common.config import load_yaml
    data = load_yaml(short_scenario(scenario, duration or load_yaml(scenario)["duration"], out_dir))
    data["control_period"] = float(period)
    out = os.path.join(out_dir, f"{data['name']}_{1e3 * period:g}ms.yaml")
    with open(out, "w", encoding="utf-8") as f:
        yaml.safe_dump(data, f, sort_keys=False)
    return out


README_FIGURES = ("fig3_paths.png", "fig4_sine_error.png", "fig5_circle_error.png", "observer_circle.png")


def update_readme(readme: str, runs, pics, fig_dir: str) -> None:
    """Replace the README's results section (between its markers) with the tables of this run
    and copy its figures to docs/figures/: the README shows generated numbers, never typed ones."""
    shown = []
    if replace_section(readme, "results", lambda: _results_body(readme, runs, pics, fig_dir, shown)):
        print(f"[experiment] README results section and {len(shown)} figures updated", flush=True)


def _results_body(readme: str, runs, pics, fig_dir: str, shown: list) -> list:
    """The results section's lines (the figures it shows copied to ``fig_dir``, named in ``shown``)."""
    import shutil
    os.makedirs(fig_dir, exist_ok=True)
    for p in pics:
        if os.path.basename(p) in README_FIGURES:
            shutil.copy2(p, os.path.join(fig_dir, os.path.basename(p)))
            shown.append(os.path.basename(p))
    rel = os.path.relpath(fig_dir, os.path.dirname(readme))
    body = ["## Results: the paper's experiment, reproduced", "",
            f"Generated by `./run.sh` from the recorded bags ({time.strftime('%Y-%m-%d')}, "
            f"`umm_bringup.report`): both paths of section 6, the plant's drag and added masses +20 %, "
            "kv and Mfr +20 % on every drive at t = 2 s. Max / RMS tool error over t >= 0.5 s, mm; "
            "the paper's maxima in brackets (its figs. 4 and 5).", ""]
    lock = report.main_lockstep(runs)
    body += report.error_table(lock) + [""]
    obs = report.observer_table(lock)
    if obs:
        body += ["Observers (estimate against the simulator's ground truth, after the first 50 ms; "
                 "detection latency after the t = 2 s friction rise):", ""] + obs + [""]
    rt = report.realtime_table(runs)
    if rt:
        body += ["Real time (the plant on the wall clock, waiting for no command; the controller answers each state "
                 "at once from the freshest P and D^; `--realtime`; composed: every node, the "
                 "recorder too, in one process, intra-process delivery; processes: every node its own process; "
                 "latency = state published to command in; the bag's receive times, composed, are when the "
                 "recorder took each message after its chain):", ""] + rt + [""]
    it = report.interface_table(runs)
    if it:
        body += ["Command interfaces (lockstep; `command_interface` of controller_node and sim_node: the paper's "
                 "armature voltage, or an amplifier in current mode commanded in A or in output-shaft N m, "
                 "docs/controller.md):", ""] + it + [""]
    sw = report.sweep_table(runs)
    if sw:
        body += ["Against the control period (lockstep and real time, both deployments):", ""] + sw
    body += [f"![{n}]({rel}/{n})" for n in shown] + ["", "Full report with every figure: `report/README.md` "
             "(regenerate from bags: `python -m umm_bringup.report bags/paper_*/`)."]
    return body


def _rtf(summary: str):
    for tok in summary.split():
        if tok.startswith("real_time_factor="):
            try:
                return float(tok.split("=", 1)[1])
            except ValueError:
                return None
    return None


if __name__ == "__main__":
    sys.exit(main())
