"""What every umm node's ``main()`` shares: parameters in (declared from the node's table with
descriptors, validated), spin, clean shutdown.

A node class builds itself from validated parameters; :func:`run_node` turns a
ConfigError raised while constructing into a one-line message and exit code 2 (nothing was
started), spins until shutdown (SIGINT/SIGTERM, or the node asking to stop), and returns the
exit code ``ros2 run`` passes on.

Executor: rclpy's ``EventsExecutor`` (rclpy >= 7.1, C++ event queue) by default: measured in
benchmarks/bench_loop.py it cuts the per-hop latency in one process from ~240 us to ~25 us and
speeds the closed loop 2.3x in one process (1.6x across processes). ``UMM_EXECUTOR=single``
selects the SingleThreadedExecutor (older rclpy has no EventsExecutor and falls back to it).
"""
from __future__ import annotations

import math
import os
import sys
import time
from typing import Callable

import rclpy
from rcl_interfaces.msg import ParameterDescriptor, ParameterType, SetParametersResult
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

from umm_common.config import ConfigError, Section, load_yaml
from umm_common.timing import InputWait, realtime_scheduling

EXIT_CONFIG = 2

_KIND_TYPES = {"float": ParameterType.PARAMETER_DOUBLE, "int": ParameterType.PARAMETER_INTEGER,
               "bool": ParameterType.PARAMETER_BOOL, "str": ParameterType.PARAMETER_STRING,
               "path": ParameterType.PARAMETER_STRING, "strings": ParameterType.PARAMETER_STRING_ARRAY,
               "floats": ParameterType.PARAMETER_DOUBLE_ARRAY}


def params_file_from_args(args) -> str | None:
    """The last ``--params-file FILE`` of a ROS command line, to name it in errors."""
    args = list(args or [])
    found = None
    for i, a in enumerate(args[:-1]):
        if a == "--params-file":
            found = args[i + 1]
    return found


def descriptor(p) -> ParameterDescriptor:
    """The rclpy descriptor of one table entry (what ``ros2 param describe`` shows).
    Dynamic typing: ``-p period:=1`` (an integer for a float) reaches the table's validation,
    which names file and field, instead of rclpy's InvalidParameterTypeException."""
    return ParameterDescriptor(name=p.name, type=_KIND_TYPES[p.resolved_kind()], description=p.description,
                               additional_constraints=p.constraints(), read_only=p.read_only,
                               dynamic_typing=True)


def parameters_label(node: Node) -> str:
    """The parameter file this process was started with (for errors), else a generic label."""
    return getattr(node.context, "umm_params_file", None) or f"parameters of {node.get_name()}"


def declare_parameters(node: Node, table, validator: Callable | None = None,
                       on_change: Callable[[dict], None] | None = None) -> dict:
    """Declare every parameter of ``table`` on ``node`` with its descriptor (parameter files
    and -p overrides win over the defaults) and return the validated values
    (``validator(section)``, default ``table.validate``; a node's ``validate_parameters`` adds
    its cross-field checks, the same function the launcher calls before anything starts): a bad
    value, or a key of the node's parameter file or overrides that
    the table does not know, is a ConfigError naming the file (the ``--params-file`` this
    process was started with) and the field. The parameters with ``read_only=False`` can then
    be changed with ``ros2 param set``: each new value goes through the same validation (a bad
    one is refused with the reason) and ``on_change({name: value})`` applies it."""
    values = {}
    for p in table:
        if not node.has_parameter(p.name):
            node.declare_parameter(p.name, p.resolved_default(), descriptor(p))
        values[p.name] = node.get_parameter(p.name).value
    for key in table.BUILTIN + table.LIFECYCLE:   # rclpy's and a managed node's own (validated with the rest)
        if node.has_parameter(key):
            values[key] = node.get_parameter(key).value
    overrides = getattr(node, "_parameter_overrides", {}) or {}
    for key, param in overrides.items():
        if key not in table and key not in table.BUILTIN and key not in table.LIFECYCLE:
            values.setdefault(key, param.value)      # reported as "unknown key" by validate()
    section = Section(values, parameters_label(node), f"{node.get_name()}.ros__parameters")
    checked = (validator or table.validate)(section)

    def validate_set(params) -> SetParametersResult:
        for prm in params:
            if prm.name in table.BUILTIN:
                continue
            try:
                table.check_one(prm.name, prm.value, f"ros2 param set {node.get_name()}")
            except ConfigError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def apply_set(params) -> None:
        changed = {prm.name: table.check_one(prm.name, prm.value) for prm in params if prm.name in table}
        checked.update(changed)
        if on_change is not None and changed:
            on_change(changed)

    node.add_on_set_parameters_callback(validate_set)
    node.add_post_set_parameters_callback(apply_set)
    if hasattr(node, "keep_parameter_callbacks"):    # a managed node: cleanup removes them
        node.keep_parameter_callbacks(("on_set", validate_set), ("post_set", apply_set))
    return checked


def now_ns(node: Node) -> int:
    """The node's ROS time (ns): /clock under use_sim_time, else the system clock, which
    time.time_ns reads as rcl does (CLOCK_REALTIME): ~1.5 us with the check, Clock.now ~6.5 us
    (per state in real time: the controller's delay compensation, the observer's command arrival)."""
    clock = node.get_clock()
    return clock.now().nanoseconds if clock.ros_time_is_active else time.time_ns()


def input_wait(node: Node, keys, wait: float, answer) -> InputWait:
    """The node's InputWait (umm_common.timing) with its one-shot wall-clock timer (created
    cancelled, armed by a state that waits); ``wait`` 0: no timer, every state answered at once."""
    from rclpy.clock import Clock, ClockType
    timer = None
    if wait > 0.0:
        timer = node.create_timer(wait, lambda: fresh.over(), clock=Clock(clock_type=ClockType.STEADY_TIME))
        timer.cancel()
    fresh = InputWait(keys, wait, answer, timer.reset if timer else None, timer.cancel if timer else None)
    return fresh


def make_executor(kind: str | None = None, context=None):
    """``events`` (default, or ``UMM_EXECUTOR``) or ``single``."""
    kind = kind or os.environ.get("UMM_EXECUTOR", "events")
    if kind == "events":
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:  # rclpy before 7.1
            kind = "single"
        else:
            return EventsExecutor(context=context)
    if kind != "single":
        raise ValueError(f"UMM_EXECUTOR must be 'events' or 'single', got {kind!r}")
    return SingleThreadedExecutor(context=context)


def wait_acked(node: Node, timeout: float = 2.0) -> None:
    """Before a node that ends on its own exits (sim_node at the scenario's end): wait until
    every reliable subscriber acknowledged what it published, else the last samples die with
    the DataWriter and the recorder or the controller never sees the final state."""
    for pub in list(node.publishers):
        try:
            pub.wait_for_all_acked(Duration(seconds=timeout))
        except Exception:  # best-effort publisher or context already shut down
            pass


def init_rclpy(args=None, context=None, **kwargs) -> bool:
    """rclpy.init, but a missing or unparsable --params-file, or a command line rcl rejects,
    is a one-line error on stderr (file and what is wrong) instead of rcl's traceback.
    The --params-file is remembered on the context (``context.umm_params_file``) so that
    declare_parameters names it in errors. False when nothing was initialised; the caller
    exits with EXIT_CONFIG."""
    argv = list(sys.argv if args is None else args)
    params_file = params_file_from_args(argv)
    try:
        if params_file:
            load_yaml(params_file)
        rclpy.init(args=args, context=context, **kwargs)
    except ConfigError as exc:
        print(f"[ERROR] {exc}", file=sys.stderr, flush=True)
        return False
    except RuntimeError as exc:      # rclpy's RCLError
        print(f"[ERROR] command line: {exc}", file=sys.stderr, flush=True)
        return False
    label = params_file
    if label and ("-p" in argv or "--param" in argv):
        label += " (with -p overrides)"
    ctx = context if context is not None else rclpy.get_default_context()
    ctx.umm_params_file = label
    return True


def shutdown_rclpy(context=None) -> None:
    """The counterpart of init_rclpy."""
    rclpy.try_shutdown(context=context)


def run_node(factory: Callable[..., Node], args=None) -> int:
    """rclpy.init, build the node, spin it until shutdown or ``node.exit_code`` is set."""
    return run_nodes([factory], args)


def process_priority(nodes) -> int:
    """The SCHED_FIFO priority a process asks for: the highest ``realtime_priority`` of its
    managed nodes (umm_common.lifecycle), 0 when none asks. Read before the nodes are configured
    (``autostart: false``: their configure reports a bad value with file and field later), so
    a value that is not a valid priority counts as 0 here."""
    values = [n.get_parameter("realtime_priority").value for n in nodes if n.has_parameter("realtime_priority")]
    return max([int(v) for v in values if isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= 99] or [0])


def run_nodes(factories, args=None, after_build: Callable | None = None) -> int:
    """rclpy.init, build every node (in order), ``after_build(nodes)``, spin them in one
    executor until shutdown or one of them sets ``exit_code`` (the simulator at the end of its
    run); that code is returned. A ConfigError while building is one line and EXIT_CONFIG,
    and nothing has started."""
    if not init_rclpy(args):
        return EXIT_CONFIG
    nodes = []

    def code():
        return next((n.exit_code for n in nodes if getattr(n, "exit_code", None) is not None), None)

    try:
        try:
            for factory in factories:
                nodes.append(factory())
            if after_build is not None:
                after_build(nodes)
        except ConfigError as exc:
            print(f"[ERROR] {exc}", file=sys.stderr, flush=True)
            return EXIT_CONFIG
        executor = make_executor()
        for node in nodes:
            executor.add_node(node)
        with realtime_scheduling(process_priority(nodes), report=lambda text: nodes[0].get_logger().warn(text)):
            while rclpy.ok() and code() is None:
                executor.spin_once(timeout_sec=0.1)
            if rclpy.ok():
                # what is still queued (a composed chain that yielded to the executor: the answers
                # to the last state) runs before the end, then every reliable subscriber acks it
                t_end = time.monotonic() + 0.5
                while time.monotonic() < t_end:
                    executor.spin_once(timeout_sec=0.02)
                for node in nodes:
                    wait_acked(node)
        return int(code() or 0)
    except (KeyboardInterrupt, ExternalShutdownException):
        return int(code() or 0)
    finally:
        for node in nodes:
            try:
                node.destroy_node()
            except Exception:  # shutting down: nothing left to report to
                pass
        shutdown_rclpy()


def warn_throttled(node: Node, key: str, text: str, period: float = 1.0) -> None:
    """``node.get_logger().warn(text)`` at most once per ``period`` s for ``key``. rclpy's own
    ``throttle_duration_sec`` inspects the caller's frame on every call, throttled or not
    (~150 us measured here): too much for a message that may come with every 1 ms state of a
    degraded run. This check costs a dictionary lookup."""
    now = time.monotonic()
    last = node.__dict__.setdefault("_umm_warned", {})
    if now - last.get(key, -math.inf) >= period:
        last[key] = now
        node.get_logger().warn(text)
