"""launch_experiment: one run of the closed loop, every node its own process, recorded. Design: docs/launcher.md.

    launch_experiment config/scenarios/paper_circle.yaml --mode acd_observer [--run NAME]

Each node is started as launch_ros does it: ``ros2 run PKG EXE --ros-args -r __node:=NAME
--params-file config/nodes/EXE.yaml -p k:=v ...`` (``ros2 run`` when it exists, else the same
lookup done by :mod:`umm_bringup.ros2run`), each in its own process group, with
stdout/stderr in ``bags/<run>/logs/<node>.log``. Before anything starts, the command line, the
scenario, every parameter file (with the run's overrides) and the files against each other are
validated (:mod:`umm_bringup.plan`). Every process is started (the recorder first); the managed
nodes (registry.MANAGED: idp, observer, controller, simulator; umm_common.lifecycle) come up
unconfigured (``autostart: false``) and the launcher drives their transitions through their
lifecycle services, waiting on each node's state: configure every one (a node that fails
configure stops the launch with its error), check that every contract edge is in the graph,
then activate them, the simulator last (it starts once the expected subscribers of
/joint_states are matched). Progress is shown in sim time
(from /clock). When the simulator is done the launcher waits for the recorder to report on
/diagnostics that it is idle (nothing arrived for its idle_time), then stops every node:
SIGINT, SIGTERM after 5 s, SIGKILL after 5 s more, the recorder last (it drains its queues and
finishes the bag). A node that dies or never comes up fails the run: the launcher names it,
prints the tail of its log, stops the rest and exits 1. Each run gets its own ROS_DOMAIN_ID (a
lock file per id) and localhost-only discovery.

``--realtime``: the plant on the wall clock (umm_bringup.registry.REALTIME_OVERRIDES: sim_node
``mode: realtime``, the other nodes ``timing: realtime``, no /clock), progress in wall time.
``--composed``: every node of the run, the recorder too, its own rclpy Node in one process and
one executor (``ros2 run umm_bringup composed_nodes``, intra-process delivery between them, the
recorder fed by call after each chain; one parameter file ``logs/composed.yaml`` with a section
per node); the process finishes the bag when the simulator is done. ``--realtime`` also names
the shipped Fast DDS profile (config/fastdds_realtime.xml, UDPv4 only) for the nodes unless the
environment names one.

Code: this module (command line, one run), :mod:`.plan` (planning and validation),
:mod:`.supervise` (processes, domain locks), :mod:`.progress` (graph watcher, progress output).
"""
from __future__ import annotations

import argparse
import glob
import os
import shutil
import signal
import sys
import time
from contextlib import ExitStack
from dataclasses import dataclass, field

import yaml

from umm_common.config import ConfigError, resolve_path, ros_parameters, safe_load
from umm_common.modes import MODES
from umm_common.timing import idle_polling

from . import ros2run
from .composition import write_parameters
from .plan import (DOMAIN_MAX, GRAPH, NODES, NodeSpec, check_domain, check_run_dir, check_run_name,  # noqa: F401
                   graph as contract_graph, looks_like_run, parse_override, plan, ros_value, validate,
                   without_recorder)
from .registry import MANAGED, REALTIME_OVERRIDES
from .progress import GraphWatcher, Progress
from .supervise import (DOMAIN_RANGE, EXIT_CONFIG, EXIT_FAILED, EXIT_INTERRUPTED, STOP_TIMEOUT,  # noqa: F401
                        DomainLock, LaunchError, NodeProcess, child_env, describe_exit, stop)

#: wall s to wait for the recorder's "idle" status once sim_node is done
IDLE_LIMIT = 30.0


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
    lost: dict = field(default_factory=dict)       # {topic: messages the recorder counted as lost}
    warnings: list = field(default_factory=list)   # the WARNING lines printed after the run


def command_line(spec: NodeSpec, use_ros2: bool | None = None) -> list[str]:
    """``ros2 run PKG EXE --ros-args -r __node:=NAME --params-file FILE -p k:=v ...`` (or the
    resolved executable with the same arguments when there is no ros2 command)."""
    argv = ["--ros-args", "-r", f"__node:={spec.name}", "--params-file", spec.params_file]
    for key, value in spec.overrides.items():
        argv += ["-p", f"{key}:={ros_value(value)}"]
    return ros2run.command(spec.package, spec.executable, argv, use_ros2=use_ros2)


# ------------------------------------------------------------------ one run
#: the Fast DDS profiles of real-time runs (config/fastdds_realtime.xml: UDPv4 only, measured there;
#: the _localhost one on the loopback interface only, for ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST)
REALTIME_DDS_PROFILE = "config/fastdds_realtime.xml"
REALTIME_DDS_PROFILE_LOCALHOST = "config/fastdds_realtime_localhost.xml"
#: the Fast DDS profile of lockstep runs: the reliable writers' heartbeat every 50 ms, so that
#: the end-of-run wait for acknowledgements is not up to Fast DDS's default 3 s
LOCKSTEP_DDS_PROFILE = "config/fastdds_lockstep.xml"
#: the variables that name a profile file: Fast DDS 2.x, Jazzy's (2.14), reads only the second;
#: Fast DDS 3.x the first (measured here: a heartbeat-period profile in FASTDDS_... alone changed
#: nothing, in FASTRTPS_... it did)
DDS_PROFILE_VARIABLES = ("FASTDDS_DEFAULT_PROFILES_FILE", "FASTRTPS_DEFAULT_PROFILES_FILE")


def dds_profile(env: dict, realtime: bool) -> str:
    """Name the shipped Fast DDS profile of the run in ``env`` (the nodes' environment), in
    every variable of DDS_PROFILE_VARIABLES, unless it already names one (the user's own
    wins). Lockstep: LOCKSTEP_DDS_PROFILE. Real time: REALTIME_DDS_PROFILE, or with
    ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (the launcher's default) the one on the loopback
    interface only, so that discovery stays on this host although the profile replaces Fast
    DDS's built-in transports. Returns the profile in force ('' = Fast DDS's defaults)."""
    own = next((env[v] for v in DDS_PROFILE_VARIABLES if env.get(v)), "")
    if own:
        return own
    if not realtime:
        path = LOCKSTEP_DDS_PROFILE
    elif env.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "").upper() == "LOCALHOST":
        path = REALTIME_DDS_PROFILE_LOCALHOST
    else:
        path = REALTIME_DDS_PROFILE
    path = resolve_path(path)
    if not os.path.isfile(path):
        return ""
    for variable in DDS_PROFILE_VARIABLES:
        env[variable] = path
    return path


def run(scenario: str, mode: str = "acd_observer", run_name: str | None = None, bags_dir: str = "bags",
        config_dir: str = "config/nodes", extra: list | None = None, overwrite: bool = False,
        domain_id: int | None = None, startup_timeout: float = 90.0, timeout: float | None = None,
        use_ros2: bool | None = None, progress=True, log=print, command=None,
        record: bool = True, realtime: bool = False, composed=False, idle_poll: bool = False) -> RunResult:
    """One run; returns a RunResult or raises LaunchError (ConfigError before anything starts).
    ``command(spec) -> argv`` replaces the ros2 run command line (benchmarks); ``record=False``
    leaves the recorder out (no bag; benchmarks). ``realtime``: the real-time overrides (the
    run's own ``extra`` win); ``composed``: every node, the recorder too, in one process (True),
    or the listed node names only (e.g. the stack without sim_node, the drives apart);
    ``idle_poll``: no CPU halts while the nodes run (umm_common.timing.idle_polling)."""
    if realtime:
        extra = list(REALTIME_OVERRIDES) + list(extra or [])
    check_domain(domain_id)
    scenario_name = os.path.splitext(os.path.basename(scenario))[0]
    run_name = check_run_name(run_name if run_name is not None else f"{scenario_name}_{mode}")
    run_dir = os.path.abspath(os.path.join(resolve_path(bags_dir), run_name))
    specs, sc = plan(scenario, mode, run_dir, config_dir, extra)       # ConfigError: nothing started
    if not record:
        specs = without_recorder(specs)
    group = composed_group(specs, composed)
    for s in specs:
        # managed nodes: the launcher drives their transitions (composed ones are configured by
        # their container, which wires their intra-process delivery; the launcher activates them)
        if s.name in MANAGED:
            s.overrides["autostart"] = False
    if group:
        # the joint_states subscriptions the simulator will see: none composed with it (every one
        # is a call), else the outside nodes', one for the composed stack's (a fan-out,
        # umm_bringup.composition) and the composed recorder's own
        next(s for s in specs if s.name == "sim_node").overrides["expected_subscribers"] = \
            expected_joint_state_subscribers([s.name for s in specs], group)
    edges = contract_graph(realtime, group)
    # composed with the simulator outside: a topic published outside is taken by one
    # subscription of the container's last node for the composed subscribers (the fan-out)
    aliases = ({(topic, n): group[-1] for topic, (pub, subs) in edges.items() if pub not in group
                for n in subs if n in group and n != "recorder_node"}
               if group and "sim_node" not in group else {})
    ctrl = next(s for s in specs if s.name == "controller_node")
    interface = ctrl.overrides.get("command_interface") or \
        ros_parameters(ctrl.params_file, ctrl.name).data.get("command_interface") or "voltage"
    how = {"timing": "realtime" if realtime else "lockstep",
           "deployment": ("composed" if len(group) == len(specs) else "composed stack, simulator apart")
           if group else "separate processes", "period": sc.control_period,
           "command_interface": interface, "idle_poll": bool(idle_poll), "parameters": node_parameters(specs)}
    launched = [s for s in specs if s.name not in group]
    if group:
        how["composed_nodes"] = list(group)
        composed_params = os.path.join(run_dir, "logs", "composed.yaml")
        launched.append(NodeSpec("composed", "umm_bringup", "composed_nodes", composed_params))
    argvs = {}
    for spec in launched:
        try:
            if spec.name == "composed":
                argvs[spec.name] = ros2run.command("umm_bringup", "composed_nodes",
                                                   ["--nodes", ",".join(group), "--ros-args", "--params-file",
                                                    spec.params_file], use_ros2=use_ros2)
            else:
                argvs[spec.name] = command(spec) if command else command_line(spec, use_ros2)
        except (ros2run.PackageNotFound, ros2run.NoExecutable, ros2run.MultipleExecutables, EnvironmentError) as exc:
            raise LaunchError(f"{spec.name}: ros2 run {spec.package} {spec.executable}: {exc}",
                              node=spec.name, code=EXIT_CONFIG) from None
    replace = check_run_dir(run_dir, overwrite)                         # LaunchError: nothing touched
    lock = DomainLock(domain_id)
    log_dir = os.path.join(run_dir, "logs")
    try:
        if replace:
            shutil.rmtree(run_dir)          # a previous run's folder (check_run_dir), nothing else
        os.makedirs(log_dir)
        if group:
            write_parameters([s for s in specs if s.name in group], composed_params)
    except OSError as exc:
        lock.release()
        raise LaunchError(f"cannot create {log_dir}: {exc}", code=EXIT_CONFIG) from None
    env = child_env(lock.domain_id, log_dir)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", env["ROS_AUTOMATIC_DISCOVERY_RANGE"])
    how["dds_profile"] = dds_profile(env, realtime)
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
    awake = ExitStack()
    try:
        if idle_poll:
            pollers = awake.enter_context(idle_polling(report=log))
            printer.line(f"idle polling: {pollers} pollers, no CPU halts while the nodes run")
        watcher = GraphWatcher(lock.domain_id, graph=edges)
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

        def owner(name):
            return procs.get(name) or procs.get("composed")

        def wait_state(name, want):
            t_end = time.monotonic() + startup_timeout
            got = None
            while time.monotonic() < t_end:
                check_alive()
                got = watcher.lifecycle_state(name, timeout=1.0)
                if got == want:
                    return
                time.sleep(0.05)
            raise LaunchError(f"{name}: lifecycle state {got or 'unknown (no get_state service)'} after "
                              f"{startup_timeout:.0f} s, expected {want}", node=name, tail=owner(name).tail())

        def transition(name, what, want):
            ok = watcher.change_state(name, what, timeout=startup_timeout)
            check_alive()
            state = watcher.lifecycle_state(name, timeout=5.0)
            if not ok or state != want:
                tail = owner(name).tail()
                why = next((ln.split("configure failed: ", 1)[1] for ln in reversed(tail.splitlines())
                            if "configure failed: " in ln), None)
                raise LaunchError(f"{name}: {what} failed" + (f": {why}" if why else f" (state {state})"),
                                  node=name, tail=tail, code=EXIT_CONFIG if why else EXIT_FAILED)

        def wait_graph(nodes, what):
            t_end = time.monotonic() + startup_timeout
            while True:
                check_alive()
                gaps = watcher.missing(nodes, aliases=aliases)
                if not gaps:
                    return
                if time.monotonic() > t_end:
                    culprit = gaps[0].split()[0]
                    raise LaunchError(f"{what}: not in the graph after {startup_timeout:.0f} s: {'; '.join(gaps[:6])}",
                                      node=culprit, tail=procs[culprit].tail() if culprit in procs else "")
                time.sleep(0.1)

        # 1. every process, the recorder first
        status["phase"] = "starting up"
        for spec in launched:
            start(spec)
        managed = [n for n in MANAGED if n in {s.name for s in specs}]
        # 2. the managed nodes in their first state: unconfigured (composed: inactive, the
        # container configured them)
        for name in managed:
            wait_state(name, "inactive" if name in group else "unconfigured")
        # 3. configure: each node loads and checks its files; a failure stops the launch with its error
        status["phase"] = "configuring"
        for name in managed:
            if name not in group:
                transition(name, "configure", "inactive")
        wait_graph({s.name for s in specs}, "start-up")
        graph = watcher.snapshot()
        printer.line(f"{len(managed)} managed nodes configured, graph connected ({time.monotonic() - t0:.1f} s)"
                     + (f" ({', '.join(group)} composed)" if group else ""))
        # 4. activate, the simulator last (it starts once its subscribers are there)
        status["phase"] = "activating"
        for name in managed:
            transition(name, "activate", "active")
        # 5. run: progress in sim time until sim_node is done
        status["phase"] = "running"
        t_run = time.monotonic()
        sim_key = "composed" if "sim_node" in group else "sim_node"
        sim = procs[sim_key]
        while sim.poll() is None:
            check_alive(allowed_done=(sim_key,))
            watcher.spin_some()
            # real time: no /clock; the plant runs on the wall clock
            sim_ns = int((time.monotonic() - t_run) * 1e9) if realtime else watcher.sim_time_ns
            printer.update(min(sim_ns, int(sc.duration * 1e9)) if sim_ns is not None else None,
                           time.monotonic() - t_run)
            if time.monotonic() - t0 > timeout:
                raise LaunchError(f"sim_node did not finish within {timeout:.0f} s "
                                  f"(sim time {((watcher.sim_time_ns or 0) * 1e-9):.3f} s of {sc.duration} s)",
                                  node="sim_node", tail=sim.tail())
            time.sleep(0.1)
        t_sim_done = time.monotonic()
        if sim.poll() != 0:
            raise LaunchError(f"sim_node failed ({describe_exit(sim.poll())})", node="sim_node", tail=sim.tail())
        check_alive(allowed_done=(sim_key,))
        printer.update(int(round(sc.duration * 1e9)), time.monotonic() - t_run, force=True)
        printer.done()
        summary = next((ln for ln in sim.tail(50).splitlines() if ln.startswith("sim_node:")), "")
        # 6. stop: once the recorder says it is idle (every node published its answers to the
        # last state, and the recorder took them), the nodes, then the recorder (it drains its
        # queues and finishes the bag)
        status["phase"] = "stopping"
        # the recorder's process: its own, or the composed stack's when the simulator is apart
        # (all composed, the process finishes the bag itself when the simulator is done)
        rec = owner("recorder_node") if record else None
        if rec is sim:
            rec = None
        if rec is not None:
            # (a recorder that never published a status: do not wait the whole limit for one)
            limit = IDLE_LIMIT if watcher.recorder_status() is not None else 3.0
            if not watcher.wait_recorder_idle(t_sim_done, limit, alive=lambda: rec.poll() is None):
                check_alive(allowed_done=(sim_key,))
                printer.line(f"recorder_node did not report idle within {limit:.0f} s; stopping anyway")
        others = [p for p in procs.values() if p is not rec]
        result_codes.update(stop(others, log=printer.line))
        if rec is not None:
            result_codes.update(stop([rec], log=printer.line))
        bad = {n: rc for n, rc in result_codes.items() if rc not in (0, None)}
        if bad:
            printer.line("nonzero exit on stop: " + ", ".join(f"{n} {describe_exit(rc)}" for n, rc in bad.items()))
        wall = time.monotonic() - t0
        result = RunResult(run=run_name, directory=run_dir, bag=run_dir, domain_id=lock.domain_id, wall_time=wall,
                           exit_codes=result_codes, graph=graph, sim_summary=summary)
        if record and not os.path.isfile(os.path.join(run_dir, "metadata.yaml")):
            raise LaunchError("recorder_node did not finish the bag (no metadata.yaml)",
                              node="recorder_node", tail=owner("recorder_node").tail())
        if record:
            result.lost = bag_losses(run_dir)
            published = _summary_int(summary, "missed_periods")
            published = None if published is None else sc.steps + 1 - published
            result.warnings = loss_warnings(run_dir, sc.steps, published,
                                            ("/joint_states", "/sim/ground_truth") if realtime else None,
                                            clock=_summary_int(summary, "clock"))
            for line in result.warnings:
                printer.warn(line)
        _write_launch_record(run_dir, scenario, mode, argvs, result, None, **how)
        printer.line(f"done in {wall:.1f} s: bag {run_dir}")
        return result
    except LaunchError as exc:
        printer.done()
        if procs:
            codes = stop([p for n, p in procs.items() if n != "recorder_node"])
            if "recorder_node" in procs:
                codes.update(stop([procs["recorder_node"]]))
            result_codes.update(codes)
        if record and needs_reindex(run_dir):
            exc.args = (f"{exc}; {recovery_hint(run_dir)}",)
        _write_launch_record(run_dir, scenario, mode, argvs, None, exc, **how)
        raise
    finally:
        for p in procs.values():
            if p.poll() is None or p.group_alive():
                stop([p])
        if watcher is not None:
            watcher.close()
        awake.close()
        lock.release()
        for s, h in old_handlers.items():
            signal.signal(s, h)


def composed_group(specs, composed) -> list:
    """The nodes composed into one process: none (False), every one (True) or the listed ones
    (names, in the plan's order; the container's last one hosts the fan-out subscriptions), which
    leave sim_node out unless they are every node. ConfigError for a name not in the run, a
    list of fewer than two, or sim_node in a partial list."""
    names = [s.name for s in specs]
    if composed is True:
        return names
    if not composed:
        return []
    wanted = [n for n in (composed.split(",") if isinstance(composed, str) else composed) if n]
    unknown = [n for n in wanted if n not in names]
    if unknown:
        problem = f"not nodes of this run: {', '.join(unknown)} (nodes: {', '.join(names)})"
    elif len(set(wanted)) < 2:
        problem = "name at least two nodes"
    elif "sim_node" in wanted and len(set(wanted)) < len(names):
        problem = "sim_node is composed with every node (--composed) or stands apart (the drives): leave it out"
    else:
        return [n for n in names if n in wanted]
    raise ConfigError("command line", f"--compose {','.join(wanted)}", problem)


def expected_joint_state_subscribers(names, group) -> int:
    """/joint_states subscriptions sim_node waits for: 0 composed with it (every one a call);
    else each outside subscriber's, one for the composed subscribers (a fan-out; one of them:
    its own), and the composed recorder's own (raw, not fanned out)."""
    if "sim_node" in group:
        return 0
    subs = [n for n in GRAPH["/joint_states"][1] if n in names]
    inside = [n for n in subs if n in group and n != "recorder_node"]
    return (sum(1 for n in subs if n not in group) + (1 if inside else 0)
            + (1 if "recorder_node" in subs and "recorder_node" in group else 0))


def needs_reindex(run_dir: str) -> bool:
    """A bag file without metadata.yaml: the recorder was killed before it finished."""
    return bool(glob.glob(os.path.join(glob.escape(run_dir), "*.mcap"))) and \
        not os.path.isfile(os.path.join(run_dir, "metadata.yaml"))


def recovery_hint(run_dir: str) -> str:
    return (f"the bag has no metadata.yaml and no MCAP summary, so seeking readers cannot open it; recover it "
            f"with: ros2 run umm_bringup reindex_bag {run_dir}  (or python -m umm_bringup.reindex {run_dir})")


#: reliable topics with exactly one message per state in a lockstep run (/clock is best effort)
PER_STEP_TOPICS = ("/joint_states", "/sim/ground_truth", "/idp/torques",
                   "/observer/disturbance", "/observer/diagnosis", "/observer/residual", "/drive_commands")


def _bag_info(run_dir: str) -> dict | None:
    try:
        with open(os.path.join(run_dir, "metadata.yaml"), encoding="utf-8") as f:
            return safe_load(f)["rosbag2_bagfile_information"]
    except (OSError, KeyError, TypeError, yaml.YAMLError):
        return None


def bag_gaps(run_dir: str, steps: int, published: int | None = None, topics=None, clock: int | None = None) -> list:
    """The per-step topics without exactly steps + 1 messages in the bag (lost: a publisher's
    keep-last history overran while the recorder was starved of CPU, or a node fell off the
    lockstep chain; see docs/recording.md), plus /clock (best effort) when it is short, as
    readable lines; [] when complete. Real time: ``published`` = the states the simulator
    published (a missed period publishes none, which is not a loss) and ``topics`` = the
    simulator's own (the other nodes answer the freshest state only, by design); ``clock`` = the
    /clock messages the simulator published (its summary's ``clock=``; sim_node
    ``clock_period``), else one per state."""
    info = _bag_info(run_dir)
    if info is None:
        return ["no metadata.yaml"]
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]}
    want = steps + 1 if published is None else published
    out = [f"bag has {counts.get(t, 0)} of {want} states on {t}" for t in (topics or PER_STEP_TOPICS)
           if counts.get(t, 0) != want]
    want_clock = steps + 1 if clock is None else clock
    if topics is None and "/clock" in counts and counts["/clock"] < want_clock:
        out.append(f"bag has {counts['/clock']} of {want_clock} messages on /clock (best effort)")
    return out


def bag_losses(run_dir: str) -> dict:
    """{topic: lost} as the recorder wrote it into metadata.yaml (custom_data
    ``umm.lost_by_topic``); {} when nothing was lost."""
    info = _bag_info(run_dir) or {}
    custom = info.get("custom_data") or {}
    try:
        lost = safe_load(custom.get("umm.lost_by_topic", "{}")) or {}
    except yaml.YAMLError:
        return {}
    return {str(t): int(n) for t, n in lost.items() if int(n) > 0}


def loss_warnings(run_dir: str, steps: int, published: int | None = None, topics=None,
                  clock: int | None = None) -> list:
    """The WARNING lines of a finished run: what the recorder counted as lost (its
    metadata.yaml custom_data), then the per-step topics whose count is short."""
    lines = []
    lost = bag_losses(run_dir)
    if lost:
        lines.append(f"recorder_node lost {sum(lost.values())} messages: "
                     + ", ".join(f"{t} {n}" for t, n in lost.items())
                     + " (rmw message-lost events and stamp gaps; custom_data in metadata.yaml)")
    return lines + bag_gaps(run_dir, steps, published, topics, clock)


def _summary_int(summary: str, key: str) -> int | None:
    """An integer ``key=N`` of sim_node's summary line (real time: missed_periods), else None."""
    for tok in summary.split():
        if tok.startswith(key + "="):
            try:
                return int(tok.split("=", 1)[1])
            except ValueError:
                return None
    return None


def _main_thread() -> bool:
    import threading
    return threading.current_thread() is threading.main_thread()


def node_parameters(specs) -> dict:
    """launch.yaml's ``parameters``: per node its parameter file and the run's overrides
    (what the node ran with, beside the copies in inputs/; umm_observer.replay starts from it)."""
    return {s.name: {"params_file": s.params_file, "overrides": dict(s.overrides)} for s in specs}


def _write_launch_record(run_dir, scenario, mode, argvs, result, error, **how) -> None:
    """launch.yaml: what ran (scenario, mode, ``how``: timing, deployment, period) and how it
    ended; the report reads it."""
    record = {"scenario": os.path.abspath(scenario), "mode": mode, **how,
              "commands": {n: " ".join(a) for n, a in argvs.items()}}
    if result is not None:
        record.update(domain_id=result.domain_id, wall_time=round(result.wall_time, 3),
                      exit_codes=result.exit_codes, graph=result.graph, sim_summary=result.sim_summary)
        if result.lost or result.warnings:
            record.update(lost=dict(result.lost), warnings=list(result.warnings))
    if error is not None:
        record.update(error=str(error), failed_node=error.node)
    try:
        with open(os.path.join(run_dir, "launch.yaml"), "w", encoding="utf-8") as f:
            yaml.safe_dump(record, f, sort_keys=False)
    except OSError:
        pass


# ------------------------------------------------------------------ command line
def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="launch_experiment", description=__doc__.split("\n\n")[0])
    parser.add_argument("scenario", help="scenario file (config/scenarios/*.yaml or your own)")
    parser.add_argument("--mode", default="acd_observer", help=f"controller mode: {', '.join(MODES)}")
    parser.add_argument("--run", help="run name: a plain folder name, the bag directory is <bags>/<run>; "
                                      "default <scenario>_<mode>")
    parser.add_argument("--bags", default="bags", help="where bag directories go (default bags/)")
    parser.add_argument("--config", default="config/nodes", help="directory of the node parameter files")
    parser.add_argument("--param", "-p", action="append", default=[], metavar="NODE:KEY:=VALUE",
                        help="override a node parameter, e.g. -p observer_node:g_star:=5000.0")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace an existing <bags>/<run> that holds a previous run "
                             "(metadata.yaml, *.mcap or logs/)")
    parser.add_argument("--domain", type=int, help=f"ROS_DOMAIN_ID 0-{DOMAIN_MAX} (default: a free one of "
                                                    f"{DOMAIN_RANGE[0]}-{DOMAIN_RANGE[1]})")
    parser.add_argument("--startup-timeout", type=float, default=90.0, help="s for every node to come up")
    parser.add_argument("--timeout", type=float, help="s for the whole run (default from the scenario)")
    parser.add_argument("--quiet", action="store_true", help="no progress output")
    parser.add_argument("--realtime", action="store_true",
                        help="the plant on the wall clock, waiting for no command, no /clock "
                             "(docs/topics.md, Real time)")
    parser.add_argument("--composed", action="store_true",
                        help="every node, the recorder too, in one process and one executor (composed_nodes)")
    parser.add_argument("--compose", metavar="NODES",
                        help="only these nodes in one process (comma-separated; every node but sim_node: the "
                             "drives apart)")
    parser.add_argument("--idle-poll", action="store_true",
                        help="no CPU halts while the nodes run: a SCHED_IDLE poller per CPU (docs/launcher.md)")
    a = parser.parse_args(argv)
    try:
        res = run(a.scenario, a.mode, a.run, a.bags, a.config, a.param, a.overwrite, a.domain,
                  a.startup_timeout, a.timeout, progress=not a.quiet, realtime=a.realtime,
                  composed=a.compose or a.composed, idle_poll=a.idle_poll)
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
