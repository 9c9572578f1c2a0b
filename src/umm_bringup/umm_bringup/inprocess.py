"""All nodes of a run in one process and one executor (integration tests, benchmark, and
``scripts/experiment.py --in-process``). Same plan, overrides and validation as the launcher
(launcher.plan); the nodes are the packages' node classes, constructed with
``parameter_overrides`` and a private rclpy Context in their own ROS domain.
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass

import yaml

from umm_common.config import load_yaml, ros_parameters
from umm_common.runtime import make_executor, process_priority
from umm_common.timing import realtime_scheduling

from . import launcher
from .composition import IntraProcess
from .registry import node_class



@dataclass
class InProcessResult:
    nodes: dict
    wall_time: float       # from the simulation's start to its end
    sim_time: float
    bag: str | None
    counts: dict
    cpu_time: float = 0.0  # s of CPU of this process from the simulation's start to its end

    @property
    def real_time_factor(self) -> float:
        return self.sim_time / max(self.wall_time, 1e-9)


def scenario_data(scenario: str, duration: float | None = None) -> dict:
    """A scenario's YAML mapping with its files made absolute (so a copy may live anywhere), with
    another duration if given (events after the end dropped)."""
    data = load_yaml(scenario)
    root = os.environ.get("UMM_ROOT", os.getcwd())

    def absolute(p):
        return p if os.path.isabs(p) else os.path.normpath(os.path.join(root, p))

    data["arm"] = {k: absolute(v) for k, v in data["arm"].items()}
    data["drives"] = absolute(data["drives"])
    if duration is not None:
        data["duration"] = float(duration)
        data["events"] = [e for e in data.get("events", []) or [] if float(e["time"]) <= duration]
    return data


def short_scenario(scenario: str, duration: float, out_dir: str) -> str:
    """A copy of a scenario with another duration (files made absolute), e.g. 0.5 s of the circle."""
    data = scenario_data(scenario, duration)
    os.makedirs(out_dir, exist_ok=True)
    out = os.path.join(out_dir, f"{data['name']}_{duration:g}s.yaml")
    with open(out, "w", encoding="utf-8") as f:
        yaml.safe_dump(data, f, sort_keys=False)
    return out


def write_launch_record(bag: str, scenario: str, mode: str, **how) -> None:
    """launch.yaml beside a bag this runner recorded (what the report reads: scenario, mode,
    timing, deployment, period), as the launcher writes it for its runs."""
    with open(os.path.join(bag, "launch.yaml"), "w", encoding="utf-8") as f:
        yaml.safe_dump({"scenario": os.path.abspath(scenario), "mode": mode, **how}, f, sort_keys=False)


def parameters(spec) -> list:
    from rclpy.parameter import Parameter
    section = ros_parameters(spec.params_file, spec.name)
    values = dict(section.data)
    values.update(spec.overrides)
    return [Parameter(k, value=v) for k, v in values.items()]


def run_in_process(scenario: str, mode: str, run_dir: str | None = None, executor: str = "events",
                   domain_id: int = 48, config_dir: str = "config/nodes", extra: list | None = None,
                   timeout: float = 600.0, record: bool = True, keep=None,
                   intra_process: bool = False) -> InProcessResult:
    """Build every node in one Context/executor, spin until sim_node is done, stop (the recorder
    drained and its bag finished). ``keep(nodes)`` is called before the nodes are destroyed.
    ``intra_process``: the per-step topics between the nodes are delivered by call
    (umm_bringup.composition), to the recorder too (serialised, after each chain), as
    ``--composed`` does; off by default here (every delivery through the middleware)."""
    import rclpy
    from rclpy.context import Context

    if run_dir is None:
        record = False
        run_dir = os.path.join("/tmp", "umm_inprocess_unused")
    specs, _sc = launcher.plan(scenario, mode, run_dir, config_dir, extra)
    if not record:
        specs = launcher.without_recorder(specs)
    elif os.path.exists(os.path.join(run_dir, "metadata.yaml")):
        import shutil
        shutil.rmtree(run_dir)
    if intra_process:
        sim_spec = next(s for s in specs if s.name == "sim_node")
        # every joint_states subscription becomes a call (the recorder's too)
        sim_spec.overrides["expected_subscribers"] = 0
    ctx = Context()
    rclpy.init(args=[], context=ctx, domain_id=domain_id)
    nodes = {}
    ex = None
    try:
        for spec in specs:
            nodes[spec.name] = node_class(spec.name)(context=ctx, parameter_overrides=parameters(spec))
        if intra_process:
            IntraProcess(list(nodes.values()), host=nodes["sim_node"]).wire()
        ex = make_executor(executor, ctx)
        for n in nodes.values():
            ex.add_node(n)
        sim = nodes["sim_node"]
        t_end = time.monotonic() + timeout
        with realtime_scheduling(process_priority(nodes.values())):
            while not sim.started and time.monotonic() < t_end:
                ex.spin_once(timeout_sec=0.01)
            t0, cpu0 = time.monotonic(), time.process_time()
            while not sim.done and time.monotonic() < t_end:
                ex.spin_once(timeout_sec=0.1)
            wall, cpu = time.monotonic() - t0, time.process_time() - cpu0
        if not sim.done:
            raise launcher.LaunchError(f"sim_node not done within {timeout} s (in-process)", node="sim_node")
        # let the last answers (the controller's reply to the final state, ...) arrive
        for _ in range(50):
            ex.spin_once(timeout_sec=0.01)
        counts = {}
        if "recorder_node" in nodes:
            from .recorder_node import drain
            drain(ex, nodes["recorder_node"], idle=0.3)
            nodes["recorder_node"].finish()
            counts = nodes["recorder_node"].counts()
            write_launch_record(run_dir, scenario, mode, timing="realtime" if sim.realtime else "lockstep",
                                deployment="composed, recorder in the process" if intra_process else "one process",
                                period=sim.sim.dt, sim_summary=sim.summary_line,
                                command_interface=nodes["controller_node"].params["command_interface"],
                                parameters=launcher.node_parameters(specs))
        if keep is not None:
            keep(nodes)
        # the simulator's own wall time (with intra-process delivery a lockstep run may happen
        # inside the spin that started it)
        wall = sim.wall_time if sim.wall_time is not None else wall
        return InProcessResult(nodes=nodes, wall_time=wall, sim_time=sim.sim.steps * sim.sim.dt,
                               bag=run_dir if record else None, counts=counts, cpu_time=cpu)
    finally:
        _teardown(ex, nodes.values(), ctx)


def run_stacks(scenario: str, mode: str, namespaces, domain_id: int = 49, config_dir: str = "config/nodes",
               extra: list | None = None, timeout: float = 300.0, keep=None) -> dict:
    """Several complete stacks (no recorder) side by side in one domain, one per namespace
    (``["left", "right"]``), in one process: each node built with ``namespace`` and ``/clock``
    remapped into it (``-r /clock:=/<ns>/clock``), as a launch file does for a namespaced
    stack in sim time. Spins until every stack's simulator is done; ``keep({ns: nodes})`` runs
    before the nodes are destroyed. Returns {ns: sim_node summary line}."""
    import rclpy
    from rclpy.context import Context

    specs, _sc = launcher.plan(scenario, mode, "/tmp/umm_stacks_unused", config_dir, extra)
    specs = launcher.without_recorder(specs)
    ctx = Context()
    rclpy.init(args=[], context=ctx, domain_id=domain_id)
    stacks = {}
    ex = None
    try:
        for ns in namespaces:
            nodes = {}
            for spec in specs:
                nodes[spec.name] = node_class(spec.name)(context=ctx, namespace=ns,
                                                         parameter_overrides=parameters(spec),
                                                         cli_args=["--ros-args", "-r", f"/clock:=/{ns}/clock"])
            stacks[ns] = nodes
        ex = make_executor("events", ctx)
        for nodes in stacks.values():
            for n in nodes.values():
                ex.add_node(n)
        t_end = time.monotonic() + timeout
        while not all(s["sim_node"].done for s in stacks.values()) and time.monotonic() < t_end:
            ex.spin_once(timeout_sec=0.05)
        for _ in range(50):
            ex.spin_once(timeout_sec=0.01)
        if keep is not None:
            keep(stacks)
        return {ns: s["sim_node"].summary_line for ns, s in stacks.items()}
    finally:
        _teardown(ex, [n for nodes in stacks.values() for n in nodes.values()], ctx)


def _teardown(ex, nodes, ctx) -> None:
    """Executor down, every node destroyed (whatever state it is in), the context shut down."""
    import rclpy
    if ex is not None:
        ex.shutdown()
    for n in nodes:
        try:
            n.destroy_node()
        except Exception:   # shutting down: nothing left to report to
            pass
    rclpy.try_shutdown(context=ctx)
