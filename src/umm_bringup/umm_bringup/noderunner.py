"""Run one umm node class with a chosen executor (benchmarks; not the normal entry points):

    python -m umm_bringup.noderunner umm_sim.sim_node:SimNode --executor events --ros-args ...

Same life cycle as umm_dynamics.node_runtime.run_node (ConfigError -> exit 2, spin until
shutdown or ``node.exit_code``), only the executor differs: ``single`` (rclpy's
SingleThreadedExecutor, what run_node uses) or ``events`` (rclpy.experimental.EventsExecutor).
"""
from __future__ import annotations

import importlib
import sys


def command(spec, executor: str = "events") -> list:
    """A launcher command line (``launcher.run(command=...)``) running the node class of
    ``spec`` through this module, with the same ROS arguments as ``ros2 run`` would get."""
    from . import launcher
    from .inprocess import CLASSES
    module, cls = CLASSES[spec.name]
    ros_args = launcher.command_line(spec, use_ros2=True)[4:]
    return [sys.executable, "-m", "umm_bringup.noderunner", f"{module}:{cls}", "--executor", executor] + ros_args


def wait_acked(node, timeout: float = 2.0) -> None:
    """Before a node that ends on its own (sim_node) exits: wait until every reliable subscriber
    acknowledged what it published, or the last samples die with the DataWriter."""
    from rclpy.duration import Duration
    for pub in list(node.publishers):
        try:
            pub.wait_for_all_acked(Duration(seconds=timeout))
        except Exception:   # best-effort publishers, shut-down context
            pass


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    target, rest = argv[0], argv[1:]
    executor = "single"
    if rest[:1] == ["--executor"]:
        executor, rest = rest[1], rest[2:]
    module, cls = target.split(":")
    klass = getattr(importlib.import_module(module), cls)
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from umm_dynamics.config import ConfigError
    from .inprocess import make_executor
    rclpy.init(args=[sys.argv[0]] + rest)
    node = None
    try:
        try:
            node = klass()
        except ConfigError as exc:
            print(f"[ERROR] {exc}", file=sys.stderr, flush=True)
            return 2
        ex = make_executor(executor, None)
        ex.add_node(node)
        while rclpy.ok() and getattr(node, "exit_code", None) is None:
            ex.spin_once(timeout_sec=0.1)
        wait_acked(node)
        return int(getattr(node, "exit_code", None) or 0)
    except (KeyboardInterrupt, ExternalShutdownException):
        return int(getattr(node, "exit_code", None) or 0)
    finally:
        if node is not None:
            try:
                if hasattr(node, "finish"):
                    node.finish()
                node.destroy_node()
            except Exception:
                pass
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
