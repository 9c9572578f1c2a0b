"""What every umm node's ``main()`` shares: parameters in, validation, spin, clean shutdown.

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

import os
import sys
from typing import Any, Callable

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .config import ConfigError, Section, load_yaml, ros_parameters

EXIT_CONFIG = 2
_command_line = None   # the arguments init_rclpy was given, so read_parameters can name the file

#: History depth of the per-step topics (docs/topics.md). Deep enough that a subscriber starved
#: of CPU for ~100 ms (the recorder on a loaded 2-core machine, or a node off the lockstep chain
#: in pid mode) loses nothing; the cost is memory only.
STATE_DEPTH = 100


def state_qos() -> QoSProfile:
    """Reliable, volatile, keep last STATE_DEPTH: every per-step topic, both ends."""
    return QoSProfile(depth=STATE_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)


def latched_qos() -> QoSProfile:
    """Reliable, transient local, depth 1: /reference_trajectory and /reference_path, so a node
    that starts later still gets the reference."""
    return QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL, history=HistoryPolicy.KEEP_LAST)


def clock_qos() -> QoSProfile:
    """/clock as rosgraph publishes it: best effort, depth 1."""
    return QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST)


def params_file_from_args(args) -> str | None:
    """The last ``--params-file FILE`` of a ROS command line, to name it in errors."""
    args = list(args or [])
    found = None
    for i, a in enumerate(args[:-1]):
        if a == "--params-file":
            found = args[i + 1]
    return found


def read_parameters(node: Node, defaults: dict[str, Any]) -> Section:
    """Declare ``defaults`` on ``node`` (parameter files and -p overrides win) and return
    their values as a Section for ``validate_parameters``, which checks types and ranges and
    names the parameter file given on the command line. Keys of that file the node does not
    know are included, so a typo is an error ("unknown key"), not silently ignored.
    Parameters are declared with dynamic typing: ``-p period:=1`` (an integer for a float)
    reaches the validation instead of raising rclpy's InvalidParameterTypeException."""
    descriptor = ParameterDescriptor(dynamic_typing=True)
    values = {}
    for name, default in defaults.items():
        if not node.has_parameter(name):
            node.declare_parameter(name, default, descriptor)
        values[name] = node.get_parameter(name).value
    argv = _command_line if _command_line is not None else sys.argv
    source = params_file_from_args(argv)
    if source:
        for key, value in ros_parameters(source, node.get_name()).data.items():
            values.setdefault(key, value)
    label = source or f"parameters of {node.get_name()}"
    if "-p" in argv or "--param" in argv:
        label += " (with -p overrides)"
    return Section(values, label, f"{node.get_name()}.ros__parameters")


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


def init_rclpy(args=None, **kwargs) -> bool:
    """rclpy.init, but a missing or unparsable --params-file, or a command line rcl rejects,
    is a one-line error on stderr (file and what is wrong) instead of rcl's traceback.
    False when nothing was initialised; the caller exits with EXIT_CONFIG."""
    global _command_line
    _command_line = list(sys.argv if args is None else args)
    params_file = params_file_from_args(_command_line)
    try:
        if params_file:
            load_yaml(params_file)
        rclpy.init(args=args, **kwargs)
    except ConfigError as exc:
        print(f"[ERROR] {exc}", file=sys.stderr, flush=True)
        _command_line = None
        return False
    except RuntimeError as exc:      # rclpy's RCLError
        print(f"[ERROR] command line: {exc}", file=sys.stderr, flush=True)
        _command_line = None
        return False
    return True


def shutdown_rclpy() -> None:
    """The counterpart of init_rclpy: shut down and forget the command line."""
    global _command_line
    _command_line = None
    rclpy.try_shutdown()


def run_node(factory: Callable[..., Node], args=None) -> int:
    """rclpy.init, build the node, spin it until shutdown or ``node.exit_code`` is set."""
    if not init_rclpy(args):
        return EXIT_CONFIG
    node = None
    try:
        try:
            node = factory()
        except ConfigError as exc:
            print(f"[ERROR] {exc}", file=sys.stderr, flush=True)
            return EXIT_CONFIG
        executor = make_executor()
        executor.add_node(node)
        while rclpy.ok() and getattr(node, "exit_code", None) is None:
            executor.spin_once(timeout_sec=0.1)
        if rclpy.ok():
            wait_acked(node)
        return int(getattr(node, "exit_code", None) or 0)
    except (KeyboardInterrupt, ExternalShutdownException):
        return int(getattr(node, "exit_code", None) or 0)
    finally:
        if node is not None:
            try:
                node.destroy_node()
            except Exception:  # shutting down: nothing left to report to
                pass
        shutdown_rclpy()
