"""launch_experiment: one run of the closed loop, every node its own process, recorded. Design: docs/launcher.md.

    launch_experiment config/scenarios/paper_circle.yaml --mode acd_observer [--run NAME]

Each node is started as launch_ros does it: ``ros2 run PKG EXE --ros-args -r __node:=NAME
--params-file config/nodes/EXE.yaml -p k:=v ...`` (``ros2 run`` when it exists, else the same
lookup done by :mod:`umm_bringup.ros2run`), each in its own process group, with
stdout/stderr in ``bags/<run>/logs/<node>.log``. Before anything starts, the scenario and every
parameter file (with the run's overrides) are validated by the node packages'
``validate_parameters``. The recorder comes up first, then the reference, idp, observer and
controller; when their endpoints are in the graph the simulator starts (its autostart waits for
the expected subscribers of /joint_states). Progress is shown in sim time (from /clock). When
the simulator is done every node is stopped: SIGINT, SIGTERM after 5 s, SIGKILL after 5 s more,
the recorder last (it drains its queues and finishes the bag). A node that dies or never comes
up fails the run: the launcher names it, prints the tail of its log, stops the rest and exits 1.
Each run gets its own ROS_DOMAIN_ID (a lock file per id) and localhost-only discovery.
"""
from __future__ import annotations

import argparse
import fcntl
import importlib
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field

import yaml

from umm_common.config import ConfigError, Section, resolve_path, ros_parameters
from umm_scenario.scenario import load_scenario

from umm_common.modes import MODES

from . import ros2run

DOMAIN_RANGE = (70, 101)   # <= 101: higher ids overlap Linux's ephemeral ports; tests use 20-69
STOP_TIMEOUT = 5.0
EXIT_FAILED = 1
EXIT_CONFIG = 2
EXIT_INTERRUPTED = 130


@dataclass
class NodeSpec:
    name: str
    package: str
    executable: str
    params_file: str
    overrides: dict = field(default_factory=dict)


# (name, package) in start order; the simulator is last
NODES = (
    ("recorder_node", "umm_bringup"),
    ("reference_node", "umm_controller"),
    ("idp_node", "umm_dynamics"),
    ("observer_node", "umm_observer"),
    ("controller_node", "umm_controller"),
    ("sim_node", "umm_sim"),
)
# The topic contract (docs/topics.md) as graph edges the loop needs: topic -> (publisher, subscribers)
GRAPH = {
    "/clock": ("sim_node", ("recorder_node",)),
    "/joint_states": ("sim_node", ("idp_node", "observer_node", "controller_node", "recorder_node")),
    "/sim/ground_truth": ("sim_node", ("recorder_node",)),
    "/drive_commands": ("controller_node", ("sim_node", "recorder_node")),
    "/reference_trajectory": ("reference_node", ("controller_node", "idp_node", "recorder_node")),
    "/reference_path": ("reference_node", ("recorder_node",)),
    "/idp/torques": ("idp_node", ("observer_node", "controller_node", "recorder_node")),
    "/observer/disturbance": ("observer_node", ("controller_node", "recorder_node")),
    "/observer/residual": ("observer_node", ("recorder_node",)),
}


class LaunchError(RuntimeError):
    """A run failed: ``node`` (may be None) is the culprit, ``tail`` the end of its log."""

    def __init__(self, message: str, node: str | None = None, tail: str = "", code: int = EXIT_FAILED):
        super().__init__(message)
        self.node = node
        self.tail = tail
        self.code = code

    def report(self) -> str:
        text = f"launch_experiment: {self}"
        if self.tail:
            text += f"\n---- last lines of {self.node}'s log ----\n{self.tail}\n----"
        return text


@dataclass
class RunResult:
    run: str
    directory: str
    bag: str
    domain_id: int
    wall_time: float
    exit_codes: dict
    graph: dict
    sim_summary: str = ""


# ------------------------------------------------------------------ parameters
def ros_value(value) -> str:
    """A Python value as the YAML text of ``-p key:=value`` (floats keep a '.0')."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(ros_value(v) for v in value) + "]"
    if isinstance(value, str):
        # quote when YAML would read it as something else than this string
        return value if value and yaml.safe_load(value) == value and "," not in value else "'" + value.replace("'", "''") + "'"
    return str(value)


def parse_override(text: str) -> tuple[str, str, object]:
    """``NODE:KEY:=VALUE`` (VALUE read as YAML, as rcl reads -p) -> (node, key, value)."""
    head, sep, raw = text.partition(":=")
    node, sep2, key = head.partition(":")
    if not sep or not sep2 or not node or not key:
        raise ConfigError("command line", "--param", f"expected NODE:KEY:=VALUE, got {text!r}")
    try:
        value = yaml.safe_load(raw) if raw != "" else ""
    except yaml.YAMLError as exc:
        raise ConfigError("command line", f"--param {head}", f"value is not YAML: {exc}") from None
    return node, key, value


def plan(scenario_path: str, mode: str, run_dir: str, config_dir: str = "config/nodes",
         extra: list | None = None) -> tuple[list, object]:
    """The node list of one run with their overrides, everything validated; ConfigError if
    anything is wrong (nothing has been started)."""
    scenario_path = resolve_path(scenario_path)
    scenario = load_scenario(scenario_path)
    if mode not in MODES:
        raise ConfigError("command line", "--mode", f"must be one of {list(MODES)}, got {mode!r}")
    config_dir = resolve_path(config_dir)
    arm = {"arm_urdf": scenario.arm_urdf, "arm_hydro": scenario.arm_hydro}
    drives = {"drives": scenario.drives}
    specs = []
    for name, package in NODES:
        specs.append(NodeSpec(name, package, name, os.path.join(config_dir, f"{name}.yaml")))
    by_name = {s.name: s for s in specs}
    by_name["reference_node"].overrides.update(scenario=scenario_path)
    by_name["idp_node"].overrides.update(arm)
    by_name["observer_node"].overrides.update(drives)
    by_name["controller_node"].overrides.update(drives, mode=mode)
    expected = sum(1 for n in GRAPH["/joint_states"][1] if n in by_name)
    by_name["sim_node"].overrides.update(scenario=scenario_path, expected_subscribers=expected)
    inputs = [scenario_path, scenario.arm_urdf, scenario.arm_hydro, scenario.drives] + [s.params_file for s in specs]
    by_name["recorder_node"].overrides.update(bag=os.path.abspath(run_dir), copy_files=_unique(inputs))
    for text in extra or []:
        node, key, value = parse_override(text)
        if node not in by_name:
            raise ConfigError("command line", f"--param {node}:{key}", f"unknown node (nodes: {', '.join(by_name)})")
        by_name[node].overrides[key] = value
    for spec in specs:
        validate(spec)
    return specs, scenario


def without_recorder(specs: list) -> list:
    """The plan minus the recorder, sim_node's expected_subscribers adjusted."""
    specs = [s for s in specs if s.name != "recorder_node"]
    names = {s.name for s in specs}
    sim = next(s for s in specs if s.name == "sim_node")
    sim.overrides["expected_subscribers"] = sum(1 for n in GRAPH["/joint_states"][1] if n in names)
    return specs


def _unique(items):
    out = []
    for i in items:
        if i not in out:
            out.append(i)
    return out


def validate(spec: NodeSpec) -> None:
    """The node's parameter file plus overrides through its package's ``validate_parameters``."""
    section = ros_parameters(spec.params_file, spec.name)
    section.data.update(spec.overrides)
    try:
        module = importlib.import_module(f"{spec.package}.{spec.executable}")
    except ImportError as exc:
        raise ConfigError(spec.params_file, spec.name, f"cannot import {spec.package}.{spec.executable}: {exc}") from None
    validator = getattr(module, "validate_parameters", None)
    if validator is None:
        raise ConfigError(spec.params_file, spec.name, f"{spec.package}.{spec.executable} has no validate_parameters")
    validator(section)


def command_line(spec: NodeSpec, use_ros2: bool | None = None) -> list[str]:
    """``ros2 run PKG EXE --ros-args -r __node:=NAME --params-file FILE -p k:=v ...`` (or the
    resolved executable with the same arguments when there is no ros2 command)."""
    argv = ["--ros-args", "-r", f"__node:={spec.name}", "--params-file", spec.params_file]
    for key, value in spec.overrides.items():
        argv += ["-p", f"{key}:={ros_value(value)}"]
    return ros2run.command(spec.package, spec.executable, argv, use_ros2=use_ros2)


# ------------------------------------------------------------------ domains
class DomainLock:
    """A ROS_DOMAIN_ID of DOMAIN_RANGE held for one run (flock on a file per id, so parallel
    launchers, and other users of the range, never share one)."""

    def __init__(self, domain_id: int | None = None, lock_dir: str | None = None):
        self.lock_dir = lock_dir or os.path.join(tempfile.gettempdir(), "umm_domains")
        os.makedirs(self.lock_dir, exist_ok=True)
        ids = [domain_id] if domain_id is not None else self._candidates()
        self.fd = None
        for d in ids:
            fd = os.open(os.path.join(self.lock_dir, f"{d}.lock"), os.O_RDWR | os.O_CREAT, 0o666)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                os.close(fd)
                continue
            self.fd, self.domain_id = fd, d
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
            break
        if self.fd is None:
            raise LaunchError(f"no free ROS_DOMAIN_ID in {ids[0]}..{ids[-1]} (lock files in {self.lock_dir})")

    def _candidates(self) -> list[int]:
        lo, hi = DOMAIN_RANGE
        span = hi - lo + 1
        start = (os.getpid() + int(time.time())) % span   # spread consecutive runs over the range
        return [lo + (start + k) % span for k in range(span)]

    def release(self) -> None:
        if self.fd is not None:
            fcntl.flock(self.fd, fcntl.LOCK_UN)
            os.close(self.fd)
            self.fd = None


# ------------------------------------------------------------------ processes
class NodeProcess:
    def __init__(self, spec: NodeSpec, argv: list, env: dict, log_path: str, cwd: str):
        self.spec = spec
        self.name = spec.name
        self.argv = argv
        self.log_path = log_path
        self._log = open(log_path, "wb")
        self._log.write(("$ " + " ".join(argv) + "\n").encode())
        self._log.flush()
        self.proc = subprocess.Popen(argv, env=env, cwd=cwd, stdout=self._log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, start_new_session=True)
        self.pgid = self.proc.pid

    def poll(self):
        return self.proc.poll()

    def signal(self, sig) -> None:
        try:
            os.killpg(self.pgid, sig)
        except ProcessLookupError:
            pass

    def group_alive(self) -> bool:
        try:
            os.killpg(self.pgid, 0)
            return True
        except ProcessLookupError:
            return False
        except PermissionError:
            return True

    def tail(self, lines: int = 20) -> str:
        self._log.flush()
        try:
            with open(self.log_path, "rb") as f:
                data = f.read().decode("utf-8", "replace").splitlines()
        except OSError:
            return ""
        return "\n".join(data[-lines:])

    def close(self) -> None:
        if not self._log.closed:
            self._log.close()


def describe_exit(rc: int | None) -> str:
    if rc is None:
        return "still running"
    if rc < 0:
        return f"killed by {signal.Signals(-rc).name}"
    return f"exit code {rc}"


def stop(processes: list, timeout: float = STOP_TIMEOUT, log=None) -> dict:
    """Stop these processes as launch does: SIGINT, SIGTERM after ``timeout``, SIGKILL after
    ``timeout`` more; each signal goes to the node's whole process group (``ros2 run`` and its
    child). Waits until every group is gone. Returns {name: exit code}."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        alive = [p for p in processes if p.poll() is None]
        if not alive:
            break
        if sig != signal.SIGINT and log:
            log(f"{', '.join(p.name for p in alive)} still running: {signal.Signals(sig).name}")
        for p in alive:
            p.signal(sig)
        t_end = time.monotonic() + (timeout if sig != signal.SIGKILL else 10.0)
        while time.monotonic() < t_end and any(p.poll() is None for p in alive):
            time.sleep(0.02)
    for p in processes:
        if p.poll() is None:
            p.proc.wait(timeout=5)
        # children that outlived their group leader (e.g. ros2 run's node): kill the group
        t_end = time.monotonic() + 2.0
        while p.group_alive() and time.monotonic() < t_end:
            p.signal(signal.SIGKILL)
            time.sleep(0.02)
        p.close()
    return {p.name: p.poll() for p in processes}


def _group_cpu_ticks(pgids: set) -> int | None:
    """utime + stime (clock ticks) of every process in these process groups, from /proc."""
    total = 0
    try:
        entries = os.listdir("/proc")
    except OSError:
        return None
    for e in entries:
        if not e.isdigit():
            continue
        try:
            with open(f"/proc/{e}/stat", "rb") as f:
                fields = f.read().rsplit(b")", 1)[1].split()
        except OSError:
            continue
        # after the ')': state ppid pgrp ... utime(12) stime(13), 0-based from 'state'
        if int(fields[2]) in pgids:
            total += int(fields[11]) + int(fields[12])
    return total


def wait_idle(processes: list, window: float = 0.5, threshold: float = 0.03, limit: float = 30.0) -> float:
    """Wait until these nodes are done with what they have queued: their process groups used
    less than ``threshold`` of a core over ``window`` s (at most ``limit`` s). Nodes off the
    lockstep chain (the observer in pid/acd modes, the recorder) may still be working through a
    backlog when the simulator ends; stopping them then would lose their last messages.
    Returns the time waited."""
    t0 = time.monotonic()
    pgids = {p.pgid for p in processes if p.poll() is None}
    hz = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
    last = _group_cpu_ticks(pgids)
    if last is None:
        time.sleep(1.0)
        return time.monotonic() - t0
    while time.monotonic() - t0 < limit:
        time.sleep(window)
        now = _group_cpu_ticks(pgids)
        if (now - last) / hz < threshold * window * max(len(pgids), 1):
            break
        last = now
    return time.monotonic() - t0


# ------------------------------------------------------------------ the graph
class GraphWatcher:
    """An rclpy node of the launcher in the run's domain: graph queries and /clock progress."""

    def __init__(self, domain_id: int):
        import rclpy
        from rclpy.context import Context
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock

        from .bag import cdr_stamp

        self.context = Context()
        rclpy.init(args=[], context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node("umm_launcher", context=self.context,
                                      enable_rosout=False, start_parameter_services=False)
        self.sim_time_ns = None
        self._cdr_stamp = cdr_stamp

        def on_clock(data):
            self.sim_time_ns = self._cdr_stamp(data, 0)

        self.node.create_subscription(Clock, "/clock", on_clock,
                                      QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT), raw=True)
        from rclpy.executors import SingleThreadedExecutor
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_some(self) -> None:
        for _ in range(5):
            self.executor.spin_once(timeout_sec=0)

    def snapshot(self) -> dict:
        """{topic: {"publishers": [node...], "subscribers": [node...]}} for the contract's topics."""
        out = {}
        for topic in GRAPH:
            pubs = sorted(i.node_name for i in self.node.get_publishers_info_by_topic(topic))
            subs = sorted(i.node_name for i in self.node.get_subscriptions_info_by_topic(topic)
                          if i.node_name != "umm_launcher")
            out[topic] = {"publishers": pubs, "subscribers": subs}
        return out

    def missing(self, nodes: set, snapshot: dict | None = None) -> list:
        # (only edges between started nodes count: a run without recorder has no recorder edges)
        """Contract edges among ``nodes`` not yet in the graph, as readable strings."""
        snap = snapshot or self.snapshot()
        gaps = []
        for topic, (pub, subs) in GRAPH.items():
            if pub in nodes and pub not in snap[topic]["publishers"]:
                gaps.append(f"{pub} publishes {topic}")
            for s in subs:
                if s in nodes and s not in snap[topic]["subscribers"]:
                    gaps.append(f"{s} subscribes {topic}")
        return gaps

    def close(self) -> None:
        import rclpy
        try:
            self.executor.shutdown()
            self.node.destroy_node()
        finally:
            rclpy.try_shutdown(context=self.context)


# ------------------------------------------------------------------ one run
def child_env(domain_id: int, log_dir: str) -> dict:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env["ROS_LOG_DIR"] = os.path.join(log_dir, "ros")
    env["PYTHONUNBUFFERED"] = "1"
    env["RCUTILS_COLORIZED_OUTPUT"] = "0"
    env.setdefault("UMM_ROOT", os.getcwd())
    return env


def run(scenario: str, mode: str = "acd_observer", run_name: str | None = None, bags_dir: str = "bags",
        config_dir: str = "config/nodes", extra: list | None = None, overwrite: bool = False,
        domain_id: int | None = None, startup_timeout: float = 90.0, timeout: float | None = None,
        use_ros2: bool | None = None, progress=True, log=print, command=None,
        record: bool = True) -> RunResult:
    """One run; returns a RunResult or raises LaunchError (ConfigError before anything starts).
    ``command(spec) -> argv`` replaces the ros2 run command line (benchmarks); ``record=False``
    leaves the recorder out (no bag; benchmarks)."""
    scenario_name = os.path.splitext(os.path.basename(scenario))[0]
    run_name = run_name or f"{scenario_name}_{mode}"
    run_dir = os.path.abspath(os.path.join(resolve_path(bags_dir), run_name))
    specs, sc = plan(scenario, mode, run_dir, config_dir, extra)       # ConfigError: nothing started
    if not record:
        specs = without_recorder(specs)
    argvs = {}
    for spec in specs:
        try:
            argvs[spec.name] = command(spec) if command else command_line(spec, use_ros2)
        except (ros2run.PackageNotFound, ros2run.NoExecutable, ros2run.MultipleExecutables, EnvironmentError) as exc:
            raise LaunchError(f"{spec.name}: ros2 run {spec.package} {spec.executable}: {exc}",
                              node=spec.name, code=EXIT_CONFIG) from None
    if os.path.exists(run_dir):
        if not overwrite:
            raise LaunchError(f"{run_dir} exists (use --overwrite or another --run name)", code=EXIT_CONFIG)
        shutil.rmtree(run_dir)
    log_dir = os.path.join(run_dir, "logs")
    os.makedirs(log_dir)
    lock = DomainLock(domain_id)
    env = child_env(lock.domain_id, log_dir)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", env["ROS_AUTOMATIC_DISCOVERY_RANGE"])
    timeout = timeout if timeout is not None else startup_timeout + 120.0 + 60.0 * sc.duration
    procs: dict[str, NodeProcess] = {}
    watcher = None
    t0 = time.monotonic()
    status = {"phase": "starting"}
    result_codes = {}
    interrupted = {"flag": False}
    old_handlers = {}

    def on_signal(signum, frame):
        interrupted["flag"] = True

    if _main_thread():
        for s in (signal.SIGINT, signal.SIGTERM):
            old_handlers[s] = signal.signal(s, on_signal)
    printer = Progress(run_name, sc.duration, enabled=progress, log=log)
    try:
        watcher = GraphWatcher(lock.domain_id)
        printer.line(f"domain {lock.domain_id}, logs in {log_dir}")

        def start(spec):
            procs[spec.name] = NodeProcess(spec, argvs[spec.name], env, os.path.join(log_dir, f"{spec.name}.log"),
                                           cwd=env["UMM_ROOT"])

        def check_alive(allowed_done=()):
            for p in procs.values():
                rc = p.poll()
                if rc is not None and not (p.name in allowed_done and rc == 0):
                    raise LaunchError(f"{p.name} died ({describe_exit(rc)}) while {status['phase']}",
                                      node=p.name, tail=p.tail())
            if interrupted["flag"]:
                raise LaunchError("interrupted", code=EXIT_INTERRUPTED)

        def wait_graph(nodes, what):
            t_end = time.monotonic() + startup_timeout
            while True:
                check_alive()
                gaps = watcher.missing(nodes)
                if not gaps:
                    return
                if time.monotonic() > t_end:
                    culprit = gaps[0].split()[0]
                    raise LaunchError(f"{what}: not in the graph after {startup_timeout:.0f} s: {'; '.join(gaps[:6])}",
                                      node=culprit, tail=procs[culprit].tail() if culprit in procs else "")
                time.sleep(0.1)

        # 1. everything but the simulator, recorder first
        status["phase"] = "starting up"
        for spec in specs[:-1]:
            start(spec)
        wait_graph({s.name for s in specs[:-1]}, "start-up")
        printer.line(f"{len(specs) - 1} nodes up ({time.monotonic() - t0:.1f} s); starting sim_node")
        # 2. the simulator; connected graph checked before its autostart delay ends
        start(specs[-1])
        wait_graph({s.name for s in specs}, "connecting sim_node")
        graph = watcher.snapshot()
        printer.line(f"graph connected ({time.monotonic() - t0:.1f} s)")
        # 3. run: progress in sim time until sim_node is done
        status["phase"] = "running"
        t_run = time.monotonic()
        sim = procs["sim_node"]
        while sim.poll() is None:
            check_alive(allowed_done=("sim_node",))
            watcher.spin_some()
            printer.update(watcher.sim_time_ns, time.monotonic() - t_run)
            if time.monotonic() - t0 > timeout:
                raise LaunchError(f"sim_node did not finish within {timeout:.0f} s "
                                  f"(sim time {((watcher.sim_time_ns or 0) * 1e-9):.3f} s of {sc.duration} s)",
                                  node="sim_node", tail=sim.tail())
            time.sleep(0.1)
        if sim.poll() != 0:
            raise LaunchError(f"sim_node failed ({describe_exit(sim.poll())})", node="sim_node", tail=sim.tail())
        check_alive(allowed_done=("sim_node",))
        printer.update(int(round(sc.duration * 1e9)), time.monotonic() - t_run, force=True)
        printer.done()
        summary = next((ln for ln in sim.tail(50).splitlines() if ln.startswith("sim_node:")), "")
        # 4. stop: once every node worked off its queue, the nodes, then the recorder (drains, finishes the bag)
        status["phase"] = "stopping"
        waited = wait_idle([p for n, p in procs.items() if n != "sim_node"])
        if waited > 1.5:
            printer.line(f"waited {waited:.1f} s for the nodes to work off their queues")
        others = [p for n, p in procs.items() if n != "recorder_node"]
        result_codes.update(stop(others, log=printer.line))
        if "recorder_node" in procs:
            result_codes.update(stop([procs["recorder_node"]], log=printer.line))
        bad = {n: rc for n, rc in result_codes.items() if rc not in (0, None)}
        if bad:
            printer.line("nonzero exit on stop: " + ", ".join(f"{n} {describe_exit(rc)}" for n, rc in bad.items()))
        wall = time.monotonic() - t0
        result = RunResult(run=run_name, directory=run_dir, bag=run_dir, domain_id=lock.domain_id, wall_time=wall,
                           exit_codes=result_codes, graph=graph, sim_summary=summary)
        _write_launch_record(run_dir, scenario, mode, argvs, result, None)
        if record and not os.path.isfile(os.path.join(run_dir, "metadata.yaml")):
            raise LaunchError("recorder_node did not finish the bag (no metadata.yaml)", node="recorder_node",
                              tail=procs["recorder_node"].tail())
        if record:
            for line in bag_gaps(run_dir, sc.steps):
                printer.line("WARNING: " + line)
        printer.line(f"done in {wall:.1f} s: bag {run_dir}")
        return result
    except LaunchError as exc:
        printer.done()
        if procs:
            codes = stop([p for n, p in procs.items() if n != "recorder_node"])
            if "recorder_node" in procs:
                codes.update(stop([procs["recorder_node"]]))
            result_codes.update(codes)
        _write_launch_record(run_dir, scenario, mode, argvs, None, exc)
        raise
    finally:
        for p in procs.values():
            if p.poll() is None or p.group_alive():
                stop([p])
        if watcher is not None:
            watcher.close()
        lock.release()
        for s, h in old_handlers.items():
            signal.signal(s, h)


#: reliable topics with exactly one message per state in a lockstep run (/clock is best effort)
PER_STEP_TOPICS = ("/joint_states", "/sim/ground_truth", "/idp/torques",
                   "/observer/disturbance", "/observer/residual", "/drive_commands")


def bag_gaps(run_dir: str, steps: int) -> list:
    """The per-step topics without exactly steps + 1 messages in the bag (lost: a publisher's
    keep-last history overran while the recorder was starved of CPU, or a node fell off the
    lockstep chain; see docs/recording.md), as readable lines; [] when complete."""
    try:
        info = yaml.safe_load(open(os.path.join(run_dir, "metadata.yaml"), encoding="utf-8"))
    except OSError:
        return ["no metadata.yaml"]
    counts = {t["topic_metadata"]["name"]: t["message_count"]
              for t in info["rosbag2_bagfile_information"]["topics_with_message_count"]}
    return [f"bag has {counts.get(t, 0)} of {steps + 1} states on {t}" for t in PER_STEP_TOPICS
            if counts.get(t, 0) != steps + 1]


def _main_thread() -> bool:
    import threading
    return threading.current_thread() is threading.main_thread()


def _write_launch_record(run_dir, scenario, mode, argvs, result, error) -> None:
    record = {"scenario": os.path.abspath(scenario), "mode": mode,
              "commands": {n: " ".join(a) for n, a in argvs.items()}}
    if result is not None:
        record.update(domain_id=result.domain_id, wall_time=round(result.wall_time, 3),
                      exit_codes=result.exit_codes, graph=result.graph, sim_summary=result.sim_summary)
    if error is not None:
        record.update(error=str(error), failed_node=error.node)
    try:
        with open(os.path.join(run_dir, "launch.yaml"), "w", encoding="utf-8") as f:
            yaml.safe_dump(record, f, sort_keys=False)
    except OSError:
        pass


class Progress:
    """'[run] sim 1.20 / 4.20 s  29%  wall 3.1 s  0.39x real time', once a second (\\r on a tty)."""

    def __init__(self, run_name, duration, enabled=True, log=print):
        self.run_name, self.duration, self.enabled, self.log = run_name, duration, enabled, log
        self.tty = enabled and sys.stdout.isatty()
        self._last = 0.0
        self._open = False

    def line(self, text: str) -> None:
        if not self.enabled:
            return
        if self._open:
            sys.stdout.write("\n")
            self._open = False
        self.log(f"[{self.run_name}] {text}")

    def update(self, sim_ns, wall, force=False) -> None:
        if not self.enabled or sim_ns is None:
            return
        now = time.monotonic()
        if not force and now - self._last < (0.25 if self.tty else 1.0):
            return
        self._last = now
        t = sim_ns * 1e-9
        text = (f"[{self.run_name}] sim {t:5.2f} / {self.duration:.2f} s {100 * t / self.duration:4.0f}%  "
                f"wall {wall:5.1f} s  {t / max(wall, 1e-9):.2f}x real time")
        if self.tty:
            sys.stdout.write("\r" + text)
            sys.stdout.flush()
            self._open = True
        else:
            self.log(text)

    def done(self) -> None:
        if self._open:
            sys.stdout.write("\n")
            sys.stdout.flush()
            self._open = False


# ------------------------------------------------------------------ command line
def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="launch_experiment", description=__doc__.split("\n\n")[0])
    parser.add_argument("scenario", help="scenario file (config/scenarios/*.yaml or your own)")
    parser.add_argument("--mode", default="acd_observer", help=f"controller mode: {', '.join(MODES)}")
    parser.add_argument("--run", help="run name (bag directory bags/<run>); default <scenario>_<mode>")
    parser.add_argument("--bags", default="bags", help="where bag directories go (default bags/)")
    parser.add_argument("--config", default="config/nodes", help="directory of the node parameter files")
    parser.add_argument("--param", "-p", action="append", default=[], metavar="NODE:KEY:=VALUE",
                        help="override a node parameter, e.g. -p observer_node:g_star:=5000.0")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing bags/<run>")
    parser.add_argument("--domain", type=int, help=f"ROS_DOMAIN_ID (default: a free one of {DOMAIN_RANGE[0]}-{DOMAIN_RANGE[1]})")
    parser.add_argument("--startup-timeout", type=float, default=90.0, help="s for every node to come up")
    parser.add_argument("--timeout", type=float, help="s for the whole run (default from the scenario)")
    parser.add_argument("--quiet", action="store_true", help="no progress output")
    a = parser.parse_args(argv)
    try:
        res = run(a.scenario, a.mode, a.run, a.bags, a.config, a.param, a.overwrite, a.domain,
                  a.startup_timeout, a.timeout, progress=not a.quiet)
    except ConfigError as exc:
        print(f"launch_experiment: {exc} (nothing started)", file=sys.stderr)
        return EXIT_CONFIG
    except LaunchError as exc:
        print(exc.report(), file=sys.stderr)
        return exc.code
    if a.quiet:
        print(res.bag)
    return 0


if __name__ == "__main__":
    sys.exit(main())
