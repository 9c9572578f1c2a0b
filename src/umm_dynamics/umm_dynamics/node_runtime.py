"""What every umm node's ``main()`` shares: parameters in, validation, spin, clean shutdown.

A node class builds itself from validated parameters; :func:`run_node` turns a
ConfigError raised while constructing into a one-line message and exit code 2 (nothing was
started), spins until shutdown (SIGINT/SIGTERM, or the node asking to stop), and returns the
exit code ``ros2 run`` passes on.
"""
from __future__ import annotations

import sys
from typing import Any, Callable

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

from .config import ConfigError, Section

EXIT_CONFIG = 2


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
    their values as a Section for ``validate_parameters``; the Section names the parameter
    file given on the command line, if any."""
    values = {}
    for name, default in defaults.items():
        if not node.has_parameter(name):
            node.declare_parameter(name, default)
        values[name] = node.get_parameter(name).value
    source = params_file_from_args(sys.argv) or f"parameters of {node.get_name()}"
    return Section(values, source, f"{node.get_name()}.ros__parameters")


def run_node(factory: Callable[..., Node], args=None) -> int:
    """rclpy.init, build the node, spin it until shutdown or ``node.exit_code`` is set."""
    rclpy.init(args=args)
    node = None
    try:
        try:
            node = factory()
        except ConfigError as exc:
            print(f"[ERROR] {exc}", file=sys.stderr, flush=True)
            return EXIT_CONFIG
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while rclpy.ok() and getattr(node, "exit_code", None) is None:
            executor.spin_once(timeout_sec=0.1)
        return int(getattr(node, "exit_code", None) or 0)
    except (KeyboardInterrupt, ExternalShutdownException):
        return int(getattr(node, "exit_code", None) or 0)
    finally:
        if node is not None:
            try:
                node.destroy_node()
            except Exception:  # shutting down: nothing left to report to
                pass
        rclpy.try_shutdown()
