"""The robustness study (issue 9): tool error and observer accuracy against (a) plant mismatch,
(b) fault size, (c) sensor noise, (d) an unknown payload and (e) latency, one independent lockstep
run per point, gathered into one table and one figure. Design: docs/launcher.md, "Robustness study".

    python -m umm_bringup.study [--paths circle] [--modes acd_observer,acd_observer_ff]
                                [--axes mismatch,fault,noise,payload,latency]
                                [--values mismatch=0,50 --values fault=100 ...] [--duration S]
                                [--workers 2] [--dask | --scheduler tcp://HOST:8786]
                                [--bags bags/study] [--out report/study] [--report-only]

A point is the paper's scenario with one axis moved off its value there (the baseline: 20 %
mismatch, +20 % friction at t = 2 s, exact sensors, no payload, no latency), written as a derived
scenario file (``<bags>/scenarios/<point>.yaml``) and run in lockstep by the in-process runner
(:func:`umm_bringup.inprocess.run_in_process`: every node in one process, the per-step topics
delivered by call as ``--composed`` does, a private rclpy Context, in a ROS domain held for the
point by :class:`umm_bringup.supervise.DomainLock`),
recorded to ``<bags>/<point>/`` and analysed there (:func:`umm_bringup.analysis.run_summary`).
Points are independent, so they run through an executor: a local process pool by default
(``concurrent.futures.ProcessPoolExecutor``, spawned workers), or Dask distributed (``--dask``: a
``LocalCluster``; ``--scheduler tcp://...``: the workers of a cluster, each with this repository
set up at the same path). A point that fails (a bad override, a node that dies) is reported under
its name and the others are still gathered; an unknown axis, value, path or mode is a
ConfigError before anything runs.

A point's overrides are ``{key: value}``: a dotted scenario key (``plant.hydro_scale.drag``,
``events.0.scale``; validated by the scenario loader as any scenario file is) or a node
parameter ``NODE:KEY`` (as the launcher's ``-p NODE:KEY:=VALUE``).
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
from dataclasses import dataclass, field

import yaml

from umm_common.config import ConfigError, load_yaml
from umm_common.modes import OBSERVER_MODES

SCENARIOS = {"sine": "config/scenarios/paper_sine.yaml", "circle": "config/scenarios/paper_circle.yaml"}
#: what the study runs by default (./run.sh): the circle in both observer modes
STUDY_PATHS = ("circle",)
STUDY_MODES = ("acd_observer_ff", "acd_observer")
#: s of sim time per point: the fault at t = 2 s and 1 s after it (the study's run-time budget,
#: docs/launcher.md); None runs the scenario's whole duration
STUDY_DURATION = 3.0

#: every point: the simulator's wall-clock watchdog (0 V after command_timeout wall s without a
#: command) off the lockstep result, so a loaded machine cannot change a point's numbers
NODE_OVERRIDES = {"sim_node:command_timeout": 30.0}

#: the nominal sensors of issue 9 at scale 1, for a scenario schema without sensor presets: a
#: 4096-count rotor encoder through the 100:1 gear (409600 counts per output revolution), 1 rad/s
#: rotor speed noise, 0.4 A current noise
NOMINAL_SENSORS = {"encoder_counts": 409600, "velocity": 1.0, "current": 0.4}

#: the scenario key of a sensor latency in control periods (the sensor model of issue 9); the
#: latency axis runs once the scenario loader knows it, else it is skipped with the loader's words
LATENCY_KEY = "sensors.latency"
#: axes that wait for a scenario key another part of issue 9 adds: skipped, with the reason, until then
PENDING_AXES = ("latency",)


def sensor_overrides(scale: float) -> dict:
    """The scenario's sensors at ``scale`` x nominal (0: exact). With the sensor model's presets
    in the scenario schema (``umm_scenario.scenario.SENSOR_PRESETS``, issue 9): its ``nominal``
    preset at that ``scale``; without them: NOMINAL_SENSORS with the noise std x scale and the
    quantisation step x scale (encoder counts / scale)."""
    from umm_scenario import scenario as schema
    if "nominal" in getattr(schema, "SENSOR_PRESETS", {}):
        return {"sensors.preset": "nominal", "sensors.scale": float(scale)}
    if scale == 0:
        return {"sensors.noise.velocity": 0.0, "sensors.noise.current": 0.0, "sensors.encoder_counts": 0}
    return {"sensors.noise.velocity": NOMINAL_SENSORS["velocity"] * scale,
            "sensors.noise.current": NOMINAL_SENSORS["current"] * scale,
            "sensors.encoder_counts": int(round(NOMINAL_SENSORS["encoder_counts"] / scale))}


def _hydro(percent: float) -> dict:
    s = 1.0 + percent / 100.0
    return {"plant.hydro_scale.drag": s, "plant.hydro_scale.added_mass": s, "plant.hydro_scale.added_inertia": s}


def _fault(percent: float) -> dict:
    s = 1.0 + percent / 100.0
    return {"events.0.scale": {"kv": s, "Mfr": s}}


def _payload(kg: float) -> dict:
    return {"plant.payload": None if kg == 0 else {"mass": float(kg), "center": [0.0, 0.0, 0.0], "volume": 0.0}}


NOISE_LEVELS = {"none": 0.0, "nominal": 1.0, "3x": 3.0}


@dataclass(frozen=True)
class Axis:
    name: str
    title: str                 # what the x axis is, with its unit
    values: tuple              # the default points (the baseline among them)
    baseline: object           # the value of the paper's scenarios
    overrides: object          # value -> {key: value}
    kind: str = "number"       # number | level (NOISE_LEVELS) | periods (a whole number >= 0)
    label: str = ""            # short header of the table

    def parse(self, text: str):
        """A value of this axis from the command line; ConfigError naming the axis otherwise."""
        fld = f"--values {self.name}"
        if self.kind == "level":
            if text not in NOISE_LEVELS:
                raise ConfigError("command line", fld,
                                  f"unknown noise level {text!r} (known: {', '.join(NOISE_LEVELS)})")
            return text
        try:
            v = float(text)
        except ValueError:
            raise ConfigError("command line", fld, f"must be a number ({self.title}), got {text!r}") from None
        if not math.isfinite(v):
            raise ConfigError("command line", fld, f"must be finite, got {text!r}")
        if self.kind == "periods":
            if v < 0 or v != int(v):
                raise ConfigError("command line", fld, f"must be a whole number of control periods >= 0, got {text!r}")
            return int(v)
        return int(v) if v == int(v) else v


AXES = {a.name: a for a in (
    Axis("mismatch", "plant mismatch: drag, added masses, added inertias, %", (0, 20, 50), 20, _hydro,
         label="mismatch"),
    Axis("fault", "fault: kv and Mfr rise at t = 2 s, %", (10, 20, 50, 100), 20, _fault, label="friction rise"),
    Axis("noise", "sensors: exact, nominal drive sensors, 3x as bad", ("none", "nominal", "3x"), "none",
         lambda lvl: sensor_overrides(NOISE_LEVELS[lvl]), kind="level", label="sensors"),
    Axis("payload", "unknown payload at the tool, kg", (0, 1, 2), 0, _payload, label="payload"),
    Axis("latency", "sensor latency, control periods", (0, 1, 2), 0,
         lambda n: {} if n == 0 else {LATENCY_KEY: int(n)}, kind="periods", label="latency"),
)}


def _unit(axis: Axis, value) -> str:
    if axis.kind == "periods":
        return " period" if value == 1 else " periods"
    return {"mismatch": " %", "fault": " %", "payload": " kg"}.get(axis.name, "")


@dataclass(frozen=True)
class Point:
    """One run of the study: plain data, so it travels to any executor's worker."""
    name: str
    path: str
    mode: str
    axis: str                  # the axis it belongs to ("baseline": the paper's scenario)
    value: object
    overrides: dict = field(default_factory=dict)
    duration: float | None = None
    bags: str = "bags/study"
    root: str = ""             # the repository (UMM_ROOT) on the worker


def point_name(path: str, mode: str, axis: str, value=None) -> str:
    return f"{path}_{mode}_baseline" if axis == "baseline" else f"{path}_{mode}_{axis}_{value}"


def plan(paths=STUDY_PATHS, modes=STUDY_MODES, axes=tuple(AXES), values: dict | None = None,
         duration: float | None = None, bags: str = "bags/study", root: str | None = None) -> list:
    """The points of a study: per path and mode one baseline point and every other value of every
    axis. ``values`` {axis: [value, ...]} replaces an axis's default values (and adds the axis).
    ConfigError for an unknown path, mode, axis or a value an axis cannot take, before anything
    runs."""
    root = root or os.environ.get("UMM_ROOT", os.getcwd())
    for p in paths:
        if p not in SCENARIOS:
            raise ConfigError("command line", "--paths", f"unknown path {p!r} (known: {', '.join(SCENARIOS)})")
    for m in modes:
        if m not in OBSERVER_MODES:
            raise ConfigError("command line", "--modes", f"the study judges observers: mode must be one of "
                                                         f"{', '.join(OBSERVER_MODES)}, got {m!r}")
    for a in list(axes) + list(values or {}):
        if a not in AXES:
            raise ConfigError("command line", "--axes", f"unknown axis {a!r} (known: {', '.join(AXES)})")
    if duration is not None and not (isinstance(duration, (int, float)) and duration > 0):
        raise ConfigError("command line", "--duration", f"must be > 0 s, got {duration!r}")
    bags = os.path.abspath(os.path.join(root, bags)) if not os.path.isabs(bags) else bags
    axes = [a for a in AXES if a in set(axes) | set(values or {})]
    points = []
    for p in paths:
        for m in modes:
            points.append(Point(point_name(p, m, "baseline"), p, m, "baseline", None, {}, duration, bags, root))
            for a in axes:
                ax = AXES[a]
                for v in dict.fromkeys((values or {}).get(a, ax.values)):
                    if v == ax.baseline:
                        continue          # the baseline point
                    points.append(Point(point_name(p, m, a, v), p, m, a, v, ax.overrides(v), duration, bags, root))
    return points


def parse_values(items) -> dict:
    """``["mismatch=0,50", "noise=3x"]`` -> {axis: [values]} (ConfigError: unknown axis or value)."""
    out = {}
    for item in items or []:
        name, sep, rest = item.partition("=")
        if not sep or not rest:
            raise ConfigError("command line", "--values", f"expected AXIS=V1,V2,..., got {item!r}")
        if name not in AXES:
            raise ConfigError("command line", "--values", f"unknown axis {name!r} (known: {', '.join(AXES)})")
        out[name] = [AXES[name].parse(v.strip()) for v in rest.split(",") if v.strip()]
    return out


# ------------------------------------------------------------------ one point (in a worker)
def set_key(data: dict, key: str, value, where: str) -> None:
    """``data[a][b][c] = value`` for key ``a.b.c`` (a whole-number part indexes a list); missing
    mappings are created (the scenario loader then rejects an unknown key, naming it)."""
    parts = key.split(".")
    node = data
    for i, part in enumerate(parts):
        last = i == len(parts) - 1
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise ConfigError(where, ".".join(parts[:i + 1]), f"no list entry {part!r} (the list has {len(node)})")
            part = int(part)
        elif not isinstance(node, dict):
            raise ConfigError(where, ".".join(parts[:i]), f"is not a mapping: cannot set {key}")
        if last:
            node[part] = value
            return
        if isinstance(node, dict) and not isinstance(node.get(part), (dict, list)):
            node[part] = {}
        node = node[part]


def derive_scenario(point: Point) -> str:
    """The point's scenario file: the path's scenario with the point's scenario overrides, written
    to ``<bags>/scenarios/<point>.yaml`` and validated by the scenario loader (ConfigError naming
    that file and the field)."""
    from umm_scenario.scenario import load_scenario

    from .inprocess import scenario_data
    base = os.path.join(point.root, SCENARIOS[point.path])
    data = scenario_data(base, point.duration)
    out_dir = os.path.join(point.bags, "scenarios")
    out = os.path.join(out_dir, f"{point.name}.yaml")
    for key, value in point.overrides.items():
        if ":" not in key:
            set_key(data, key, value, out)
    os.makedirs(out_dir, exist_ok=True)
    with open(out, "w", encoding="utf-8") as f:
        yaml.safe_dump(data, f, sort_keys=False)
    load_scenario(out)
    return out


def node_overrides(point: Point) -> list:
    """The point's ``NODE:KEY:=VALUE`` overrides (NODE_OVERRIDES first, the point's own win)."""
    from .plan import ros_value
    merged = dict(NODE_OVERRIDES)
    merged.update({k: v for k, v in point.overrides.items() if ":" in k})
    return [f"{k}:={ros_value(v)}" for k, v in merged.items()]


def run_point(point: Point) -> dict:
    """Run one point and analyse its bag (in the worker); never raises: a failure is the result's
    ``error``, naming the point. The result is plain data (YAML-safe)."""
    t0, cpu0 = time.monotonic(), time.process_time()
    out = _result(point)
    os.environ.setdefault("UMM_ROOT", point.root)
    try:
        from . import launcher
        from .inprocess import run_in_process
        from .supervise import DomainLock
        scenario = derive_scenario(point)
        sim = {}

        def keep(nodes):
            s = nodes["sim_node"]
            sim.update(summary=s.summary_line, timeouts=int(s.timeouts), steps=int(s.sim.steps),
                       clock=s.clock_published if s.clock_pub is not None else None)

        lock = DomainLock()
        try:
            with _output_to(out["log"]):
                # composed delivery (by call, the recorder too): the same bags bit for bit as
                # through the middleware (lockstep), measured 10.3-11.1 -> 6.5 s a 3 s point
                run_in_process(scenario, point.mode, run_dir=out["bag"], domain_id=lock.domain_id,
                               extra=node_overrides(point), keep=keep, intra_process=True)
        finally:
            lock.release()
        out.update(summarise(out["bag"]))
        out["timeouts"] = sim.get("timeouts")
        out["gaps"] = launcher.bag_gaps(out["bag"], sim["steps"], clock=sim.get("clock")) if "steps" in sim else []
    except ConfigError as exc:
        out["error"] = f"{point.name}: {exc}"
    except Exception as exc:            # a point that fails names itself; the study goes on
        out["error"] = f"{point.name}: {type(exc).__name__}: {exc} (log: {out['log']})"
    out["wall_s"] = round(time.monotonic() - t0, 2)
    out["cpu_s"] = round(time.process_time() - cpu0, 2)      # the worker's CPU for this point
    return out


class _output_to:
    """The process's stdout and stderr (file descriptors 1 and 2: the nodes' rcutils log lines
    too) into ``path`` while a point runs, so parallel points do not interleave on the terminal."""

    def __init__(self, path: str):
        self.path = path

    def __enter__(self):
        os.makedirs(os.path.dirname(self.path), exist_ok=True)
        sys.stdout.flush(), sys.stderr.flush()
        self.saved = [os.dup(1), os.dup(2)]
        self.f = open(self.path, "wb")
        os.dup2(self.f.fileno(), 1), os.dup2(self.f.fileno(), 2)
        return self

    def __exit__(self, *exc):
        sys.stdout.flush(), sys.stderr.flush()
        for fd, saved in zip((1, 2), self.saved):
            os.dup2(saved, fd)
            os.close(saved)
        self.f.close()
        return False


def summarise(bag: str) -> dict:
    """The study's numbers of one point's bag (umm_bringup.analysis.run_summary)."""
    from .analysis import run_summary
    from .report import read_bag
    return run_summary(read_bag(bag))


# ------------------------------------------------------------------ executors
def run_points(points: list, workers: int = 2, dask: bool = False, scheduler: str | None = None,
               log=print) -> list:
    """Every point through an executor, results in the points' order. Local process pool by
    default (spawned workers: no rclpy state inherited); ``dask``: a dask.distributed
    LocalCluster of ``workers`` single-threaded worker processes; ``scheduler``: the cluster
    at that address. A worker that dies fails its point only."""
    if not points:
        return []
    t0 = time.monotonic()
    results = {}

    def done(point, res):
        results[point.name] = res
        state = f"failed: {res['error']}" if res.get("error") else f"{res['wall_s']:.1f} s"
        log(f"[study] {len(results)}/{len(points)} {point.name}: {state} ({time.monotonic() - t0:.0f} s so far)")

    if dask or scheduler:
        Client, LocalCluster, dask_completed = dask_client_api()
        cluster = None
        if scheduler:
            client = Client(scheduler)
        else:
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   dashboard_address=None)
            client = Client(cluster)
        try:
            futures = {client.submit(run_point, p, key=f"umm-study-{p.name}", pure=False, retries=0): p
                       for p in points}
            for fut in dask_completed(list(futures)):
                p = futures[fut]
                try:
                    res = fut.result()
                except Exception as exc:         # the worker died (or the task could not run)
                    res = _failed(p, exc)
                done(p, res)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    else:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed
        with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as ex:
            futures = {ex.submit(run_point, p): p for p in points}
            for fut in as_completed(futures):
                p = futures[fut]
                try:
                    res = fut.result()
                except Exception as exc:         # BrokenProcessPool: a worker died
                    res = _failed(p, exc)
                done(p, res)
    return [results[p.name] for p in points]


def _result(point: Point) -> dict:
    return {"name": point.name, "path": point.path, "mode": point.mode, "axis": point.axis, "value": point.value,
            "duration": point.duration, "bag": os.path.join(point.bags, point.name),
            "log": os.path.join(point.bags, "logs", f"{point.name}.log"), "error": None, "wall_s": None}


def dask_client_api():
    """(Client, LocalCluster, as_completed) of dask.distributed; ConfigError when it is not installed."""
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError as exc:
        raise ConfigError("command line", "--dask / --scheduler",
                          f"needs dask[distributed] (requirements.txt; scripts/setup.sh installs it): {exc}") from None
    return Client, LocalCluster, as_completed


def _failed(point: Point, exc) -> dict:
    out = _result(point)
    out["error"] = f"{point.name}: {type(exc).__name__}: {exc}"
    return out


def skipped_axes(points: list) -> dict:
    """{axis: reason} for the axes whose overrides the scenario loader does not know yet (the
    latency axis until the sensor model has LATENCY_KEY): checked once, on the first point of
    the axis, before anything runs; their points are dropped."""
    import tempfile
    out = {}
    for axis in sorted({p.axis for p in points if p.axis in PENDING_AXES}):
        p = next(p for p in points if p.axis == axis)
        with tempfile.TemporaryDirectory() as tmp:
            probe = Point(p.name, p.path, p.mode, p.axis, p.value, p.overrides, p.duration, tmp, p.root)
            try:
                derive_scenario(probe)
            except ConfigError as exc:
                where = os.path.join(tmp, "scenarios", f"{p.name}.yaml")
                msg = str(exc).replace(where + ": ", "")
                out[axis] = (f"the scenario schema has no {LATENCY_KEY} yet (the sensor model of issue 9); "
                             f"the loader says: {msg}")
    return out


def study(points: list, workers: int = 2, dask: bool = False, scheduler: str | None = None,
          report_only: bool = False, log=print) -> tuple[list, dict]:
    """The study's results and its skipped axes: the points of axes the scenario schema cannot
    express yet are dropped with a reason; the rest run (or, ``report_only``, their existing bags
    are analysed again)."""
    skipped = skipped_axes(points)
    todo = [p for p in points if p.axis not in skipped]
    for a, why in skipped.items():
        log(f"[study] axis {a} skipped: {why}")
    if report_only:
        results = []
        for p in todo:
            try:
                res = _result(p)
                res.update(summarise(res["bag"]))
            except Exception as exc:
                res = _failed(p, exc)
            results.append(res)
        return results, skipped
    return run_points(todo, workers, dask, scheduler, log), skipped


# ------------------------------------------------------------------ output
def _cell(res) -> list:
    if res is None:
        return ["-", "-", "-"]
    if res.get("error"):
        return ["**failed**", "-", "-"]
    warn = " (!)" if res.get("timeouts") or res.get("gaps") else ""
    tool = f"{res['max_mm']:.2f} / {res['rms_mm']:.2f}{warn}"
    nrms = "-" if res.get("nrms_worst") is None else f"{100 * res['nrms_worst']:.1f} %"
    if res.get("fault_time") is None:
        det = "no fault"
    else:
        lat = res.get("latency_worst_s")
        det = "not detected" if lat is None else f"{1e3 * lat:.0f} ms"
        if res.get("undetected"):
            det += f" ({res['undetected']} joint{'s' if res['undetected'] > 1 else ''} not)"
    det += f", {res.get('false_alarms') or 0}"
    return [tool, nrms, det]


def table(results: list, skipped: dict | None = None) -> list:
    """Markdown lines: per path one table, a row per axis value (the baseline in bold), per mode
    the tool error max / RMS (mm, t >= 0.5 s), the worst joint's observer NRMS and the worst
    joint's detection latency with the alarms before the fault (false alarms, or an unknown
    payload detected); then failed and skipped points."""
    lines = []
    paths = [p for p in SCENARIOS if any(r["path"] == p for r in results)]
    for path in paths:
        rs = [r for r in results if r["path"] == path]
        modes = [m for m in STUDY_MODES if any(r["mode"] == m for r in rs)] + \
            sorted({r["mode"] for r in rs} - set(STUDY_MODES))
        head = "| axis | value | " + " | ".join(
            f"{m}: tool max / RMS, mm | {m}: worst NRMS | {m}: worst detection, alarms before the fault"
            for m in modes) + " |"
        lines += [f"{path}:", "", head, "|---|---|" + "---|" * (3 * len(modes))]
        for a, ax in AXES.items():
            vals = {r["value"] for r in rs if r["axis"] == a} | {ax.baseline}
            if a in (skipped or {}):
                vals |= set(ax.values)
            vals = sorted(vals, key=_order_key(ax))
            if not any(r["axis"] == a for r in rs) and a not in (skipped or {}):
                continue
            for v in vals:
                cells = []
                for m in modes:
                    key = "baseline" if v == ax.baseline else a
                    res = next((r for r in rs if r["mode"] == m and r["axis"] == key
                                and (key == "baseline" or r["value"] == v)), None)
                    if res is None and a in (skipped or {}) and v != ax.baseline:
                        cells += ["skipped", "-", "-"]
                    else:
                        cells += _cell(res)
                shown = f"**{v}{_unit(ax, v)}** (paper)" if v == ax.baseline else f"{v}{_unit(ax, v)}"
                lines.append(f"| {ax.label} | {shown} | " + " | ".join(cells) + " |")
        lines.append("")
    failed = [r for r in results if r.get("error")]
    if failed:
        lines += ["Failed points (the others are in the table):", ""] + [f"- {r['error']}" for r in failed] + [""]
    flagged = [r for r in results if not r.get("error") and (r.get("timeouts") or r.get("gaps"))]
    if flagged:
        lines += ["(!) not a clean lockstep run (watchdog timeouts or gaps in the bag): "
                  + "; ".join(f"{r['name']}: timeouts {r.get('timeouts')}, {'; '.join(r.get('gaps') or [])}"
                              for r in flagged), ""]
    for a, why in (skipped or {}).items():
        lines += [f"Axis {a} skipped: {why}.", ""]
    return lines


def _order_key(ax: Axis):
    if ax.kind == "level":
        order = list(NOISE_LEVELS)
        return lambda v: order.index(v) if v in order else len(order)
    return lambda v: float(v)


def figure(results: list, out_png: str, skipped: dict | None = None) -> str | None:
    """Tool error (max solid, RMS dashed) and the worst observer NRMS against every axis, a
    column per axis, a line per path and mode; the baseline value marked."""
    ok = [r for r in results if not r.get("error")]
    if not ok:
        return None
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    axes = [a for a in AXES if any(r["axis"] == a for r in ok) or a in (skipped or {})]
    from matplotlib.ticker import FuncFormatter
    fig, grid = plt.subplots(2, len(axes), figsize=(3.3 * len(axes), 5.6), squeeze=False, sharey="row")
    colours = {"acd_observer": "r", "acd_observer_ff": "b"}
    combos = sorted({(r["path"], r["mode"]) for r in ok})
    for col, a in enumerate(axes):
        ax_def = AXES[a]
        top, bottom = grid[0, col], grid[1, col]
        if a in (skipped or {}) and not any(r["axis"] == a for r in ok):
            for g in (top, bottom):
                g.text(0.5, 0.5, "skipped:\nno latency in\nthe sensor model yet", ha="center", va="center",
                       transform=g.transAxes, fontsize=8, color="0.4")
                g.set_xticks([])
                g.tick_params(labelleft=False)
            top.set_title(ax_def.label, fontsize=9)
            continue
        for path, mode in combos:
            pts = [r for r in ok if r["path"] == path and r["mode"] == mode
                   and (r["axis"] == a or r["axis"] == "baseline")]
            pts = [(ax_def.baseline if r["axis"] == "baseline" else r["value"], r) for r in pts]
            pts.sort(key=lambda vr: _order_key(ax_def)(vr[0]))
            xs = [_x(ax_def, v) for v, _ in pts]
            c = colours.get(mode, "k")
            lab = f"{path} {mode}" if len(STUDY_PATHS) > 1 or len({p for p, _ in combos}) > 1 else mode
            top.plot(xs, [r["max_mm"] for _, r in pts], c + "-o", ms=3, lw=1, label=f"{lab} max")
            top.plot(xs, [r["rms_mm"] for _, r in pts], c + "--s", ms=3, lw=1, label=f"{lab} RMS")
            bottom.plot(xs, [100 * (r["nrms_worst"] if r["nrms_worst"] is not None else float("nan"))
                             for _, r in pts], c + "-o", ms=3, lw=1, label=lab)
        for g in (top, bottom):
            g.axvline(_x(ax_def, ax_def.baseline), color="0.6", ls=":", lw=1)
            g.grid(True, alpha=0.3)
            if ax_def.kind == "level":
                g.set_xticks(range(len(NOISE_LEVELS)), list(NOISE_LEVELS))
        bottom.axhline(10.0, color="0.4", ls="--", lw=0.8)
        bottom.set_yscale("log")
        bottom.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        bottom.yaxis.set_minor_formatter(FuncFormatter(lambda v, _: ""))
        top.set_title(ax_def.label, fontsize=9)
        bottom.set_xlabel(ax_def.title, fontsize=7)
    grid[0, 0].set_ylabel("tool error, mm (t >= 0.5 s)")
    grid[1, 0].set_ylabel("worst observer NRMS, % (log)")
    grid[0, 0].legend(fontsize=6)
    fig.suptitle("Robustness: one axis off the paper's scenario at a time (dotted: the paper's value; "
                 "dashed: 10 % NRMS)", fontsize=9)
    fig.tight_layout()
    os.makedirs(os.path.dirname(os.path.abspath(out_png)), exist_ok=True)
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
    return out_png


def _x(ax: Axis, v):
    return list(NOISE_LEVELS).index(v) if ax.kind == "level" else float(v)


def write(results: list, skipped: dict, out: str, wall: float | None = None) -> tuple[list, str | None]:
    """``<out>/robustness.yaml`` (every result), ``robustness.png`` and ``robustness.md``; returns
    (the markdown lines of the section body, the figure)."""
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(out, "robustness.yaml"), "w", encoding="utf-8") as f:
        yaml.safe_dump({"results": results, "skipped": skipped}, f, sort_keys=False)
    png = figure(results, os.path.join(out, "robustness.png"), skipped)
    lines = describe(results, wall) + [""] + table(results, skipped)
    with open(os.path.join(out, "robustness.md"), "w", encoding="utf-8") as f:
        pic = ["![robustness.png](robustness.png)"] if png else []
        f.write("\n".join(["# Robustness", ""] + lines + pic) + "\n")
    return lines, png


def describe(results: list, wall: float | None) -> list:
    n = len(results)
    modes = sorted({r["mode"] for r in results})
    dur = sorted({r.get("duration") for r in results} - {None})
    text = (f"Generated by the robustness study (`umm_bringup.study`, run by `./run.sh`; "
            f"{time.strftime('%Y-%m-%d')}): {n} lockstep runs of "
            f"{', '.join(sorted({r['path'] for r in results}))} in {', '.join(modes)}, each the paper's scenario "
            "with one axis moved (the paper's value in bold: 20 % hydrodynamic mismatch, kv and Mfr +20 % at "
            "t = 2 s, exact sensors, no payload, no latency). Tool error max / RMS over t >= 0.5 s; observers: "
            "the worst joint's NRMS error (after 50 ms) and detection latency after the fault, alarms "
            "before it (all joints: false alarms, or an unknown payload detected). NRMS and maxima are over "
            "the study's runs, shorter than the full paths above, so they differ from the results table.")
    if dur:
        text += f" Runs of {', '.join(f'{d:g}' for d in dur)} s."
    if wall is not None:
        text += f" Study wall time {wall:.0f} s."
    return [text]


def load_results(out: str) -> tuple[list, dict]:
    data = load_yaml(os.path.join(out, "robustness.yaml"))
    return data.get("results") or [], data.get("skipped") or {}


# ------------------------------------------------------------------ command line
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="umm_bringup.study", description=__doc__.split("\n\n")[0])
    ap.add_argument("--paths", default=",".join(STUDY_PATHS), help=f"of {', '.join(SCENARIOS)}")
    ap.add_argument("--modes", default=",".join(STUDY_MODES), help=f"of {', '.join(OBSERVER_MODES)}")
    ap.add_argument("--axes", default=",".join(AXES), help=f"of {', '.join(AXES)}")
    ap.add_argument("--values", action="append", default=[], metavar="AXIS=V1,V2",
                    help="an axis's points instead of its defaults, e.g. --values payload=0.5,4")
    ap.add_argument("--duration", type=float, default=STUDY_DURATION,
                    help=f"s of sim time per point (default {STUDY_DURATION:g}; 0: the scenario's whole run)")
    ap.add_argument("--workers", type=int, default=2, help="local worker processes (pool or LocalCluster)")
    ap.add_argument("--dask", action="store_true", help="run the points on a dask.distributed LocalCluster")
    ap.add_argument("--scheduler", help="run the points on the Dask cluster at this address (tcp://HOST:PORT)")
    ap.add_argument("--bags", default="bags/study", help="where the points' bags go (default bags/study)")
    ap.add_argument("--out", default="report/study", help="robustness.md/.png/.yaml go here")
    ap.add_argument("--report-only", action="store_true", help="analyse the existing bags again, run nothing")
    a = ap.parse_args(argv)
    try:
        if a.workers < 1:
            raise ConfigError("command line", "--workers", f"must be >= 1, got {a.workers}")
        if a.dask or a.scheduler:
            dask_client_api()
        points = plan([p for p in a.paths.split(",") if p], [m for m in a.modes.split(",") if m],
                      [x for x in a.axes.split(",") if x], parse_values(a.values), a.duration or None, a.bags)
    except ConfigError as exc:
        print(f"umm_bringup.study: {exc} (nothing started)", file=sys.stderr)
        return 2
    t0 = time.monotonic()
    results, skipped = study(points, a.workers, a.dask, a.scheduler, a.report_only)
    lines, png = write(results, skipped, a.out, None if a.report_only else time.monotonic() - t0)
    print("\n".join(lines))
    cpu = sum(r.get("cpu_s") or 0.0 for r in results)
    print(f"[study] {len(results)} points in {time.monotonic() - t0:.0f} s (the points' CPU {cpu:.0f} s): "
          f"{os.path.join(a.out, 'robustness.md')}")
    return 1 if any(r.get("error") for r in results) else 0


if __name__ == "__main__":
    sys.exit(main())
