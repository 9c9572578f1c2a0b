"""Planning one launcher run, and validating all of it before anything starts (docs/launcher.md).

:func:`plan` turns a scenario, a mode and the ``-p`` overrides into the node list of a run
(:class:`NodeSpec`, start order) with every per-run override. It checks

- the scenario (``umm_scenario.scenario.load_scenario``) and the mode;
- every node's parameter file plus the run's overrides, through the node package's own
  ``validate_parameters`` (sim_node's checks its ``internal_step`` against the scenario's
  control period, path parameters must name existing files, ...);
- the files against each other: the arm (URDF + hydrodynamics, ``umm_dynamics.load_arm``: every
  hydrodynamics link is a moving URDF link), every drives file against the arm's joints
  (``umm_dynamics.load_drives(file, arm.joint_names)``: the same joints, every drive parameter
  given), the nodes' ``joint_names``, a plant arm given to sim_node, and every scenario event's
  joints.

Any problem is a :class:`~umm_common.config.ConfigError` naming file and field, raised before a
process, a lock or a folder exists. :func:`check_run_name`, :func:`check_domain` and
:func:`check_run_dir` are the command-line checks of the same phase.
"""
from __future__ import annotations

import importlib
import os
from dataclasses import dataclass, field

import yaml

from umm_common.config import ConfigError, load_yaml, resolve_path, ros_parameters, safe_load
from umm_common.modes import MODES

from umm_scenario.scenario import load_scenario

from .registry import NODES as REGISTRY
from .supervise import EXIT_CONFIG, LaunchError

#: valid ROS_DOMAIN_IDs: 0..101 on Linux with the default port mapping (see check_domain)
DOMAIN_MIN, DOMAIN_MAX = 0, 101
#: what makes a folder a previous run (the only kind --overwrite deletes)
RUN_MARKERS = ("metadata.yaml", "*.mcap", "logs/")


@dataclass
class NodeSpec:
    name: str
    package: str
    executable: str
    params_file: str
    overrides: dict = field(default_factory=dict)


# (name, package) in start order, from the one registry; the simulator is last
NODES = tuple((name, package) for name, (package, _module, _cls) in REGISTRY.items())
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
    "/observer/diagnosis": ("observer_node", ("recorder_node",)),
    "/observer/residual": ("observer_node", ("recorder_node",)),
}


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
        return (value if value and safe_load(value) == value and "," not in value
                else "'" + value.replace("'", "''") + "'")
    return str(value)


def parse_override(text: str) -> tuple[str, str, object]:
    """``NODE:KEY:=VALUE`` (VALUE read as YAML, as rcl reads -p) -> (node, key, value)."""
    head, sep, raw = text.partition(":=")
    node, sep2, key = head.partition(":")
    if not sep or not sep2 or not node or not key:
        raise ConfigError("command line", "--param", f"expected NODE:KEY:=VALUE, got {text!r}")
    try:
        value = safe_load(raw) if raw != "" else ""
    except (yaml.YAMLError, UnicodeError) as exc:
        raise ConfigError("command line", f"--param {head}", f"value is not YAML: {exc}") from None
    return node, key, value


# ------------------------------------------------------------------ command line checks
def check_run_name(name) -> str:
    """A run name is a plain folder name inside ``--bags``: not empty, no '/', not '.' or
    '..' nor anything else starting with '.'. ConfigError otherwise."""
    bad = None
    if not isinstance(name, str) or not name:
        bad = "must not be empty"
    elif "/" in name or os.sep in name or (os.altsep and os.altsep in name):
        bad = "must be a plain folder name (no '/')"
    elif name.startswith("."):
        bad = "must not start with '.' (no '.', '..' or hidden folders)"
    elif "\0" in name or name.strip() != name:
        bad = "must not contain NUL or leading/trailing blanks"
    if bad:
        raise ConfigError("command line", "--run", f"{bad}: the run's folder is <bags>/<run>, got {name!r}")
    return name


def check_domain(domain_id) -> int | None:
    """None (pick a free one) or a ROS domain id valid on this platform: 0..101. ConfigError
    otherwise, saying why."""
    if domain_id is None:
        return None
    if isinstance(domain_id, bool) or not isinstance(domain_id, int):
        raise ConfigError("command line", "--domain", f"must be an integer 0..{DOMAIN_MAX}, got {domain_id!r}")
    if not DOMAIN_MIN <= domain_id <= DOMAIN_MAX:
        raise ConfigError(
            "command line", "--domain",
            f"must be {DOMAIN_MIN}..{DOMAIN_MAX}, got {domain_id}: with the default DDS port mapping "
            f"(ports 7400 + 250 x id + ...) ids above {DOMAIN_MAX} reach Linux's ephemeral port range "
            "(32768-60999) and collide with other programs' ports, 232 is the largest id any DDS can map, "
            "and ids are never negative")
    return domain_id


def looks_like_run(run_dir: str) -> bool:
    """A previous run's folder: it holds metadata.yaml, a *.mcap file or logs/."""
    try:
        entries = os.listdir(run_dir)
    except OSError:
        return False
    return ("metadata.yaml" in entries or any(e.endswith(".mcap") for e in entries)
            or os.path.isdir(os.path.join(run_dir, "logs")))


def check_run_dir(run_dir: str, overwrite: bool) -> bool:
    """Whether ``run_dir`` must be deleted before the run (``overwrite`` and a previous run
    there); LaunchError (exit 2, nothing touched) when it exists and may not be replaced:
    without --overwrite, or when it does not look like a previous run (no metadata.yaml,
    *.mcap or logs/), or is a file or a symbolic link."""
    if not os.path.lexists(run_dir):
        return False
    if not overwrite:
        raise LaunchError(f"{run_dir} exists (use --overwrite or another --run name)", code=EXIT_CONFIG)
    if os.path.islink(run_dir) or not os.path.isdir(run_dir):
        raise LaunchError(f"{run_dir} exists and is not a run folder "
                          f"({'a symbolic link' if os.path.islink(run_dir) else 'not a directory'}): "
                          "--overwrite only replaces a previous run's folder; nothing deleted", code=EXIT_CONFIG)
    if not looks_like_run(run_dir):
        raise LaunchError(f"{run_dir} exists but does not look like a previous run (no metadata.yaml, *.mcap "
                          "or logs/ in it): --overwrite only replaces a previous run's folder; nothing deleted "
                          "(move it away or choose another --run name)", code=EXIT_CONFIG)
    return True


# ------------------------------------------------------------------ the plan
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
    by_name["observer_node"].overrides.update(drives, control_period=scenario.control_period)
    by_name["controller_node"].overrides.update({**drives, **arm}, mode=mode,
                                               control_period=scenario.control_period)
    expected = sum(1 for n in GRAPH["/joint_states"][1] if n in by_name)
    by_name["sim_node"].overrides.update(scenario=scenario_path, expected_subscribers=expected)
    inputs = [scenario_path, scenario.arm_urdf, scenario.arm_hydro, scenario.drives] + [s.params_file for s in specs]
    by_name["recorder_node"].overrides.update(bag=os.path.abspath(run_dir), copy_files=_unique(inputs))
    for text in extra or []:
        node, key, value = parse_override(text)
        if node not in by_name:
            raise ConfigError("command line", f"--param {node}:{key}", f"unknown node (nodes: {', '.join(by_name)})")
        by_name[node].overrides[key] = value
    values = {spec.name: validate(spec) for spec in specs[1:]}
    # observer_node reads the controller's commands (use_drive_commands): unless given, its
    # command_interface is the controller's (an explicit different one is refused in check_files)
    obs = by_name.get("observer_node")
    if (obs is not None and "controller_node" in values and "command_interface" not in obs.overrides
            and values["observer_node"]["command_interface"] != values["controller_node"]["command_interface"]):
        obs.overrides["command_interface"] = values["controller_node"]["command_interface"]
        values["observer_node"] = validate(obs)
    # the recorder checks the stamps of the per-step topics for gaps (lost messages) when the
    # run is in lockstep (stamps exactly k x control_period); real time has jitter
    if values["sim_node"]["mode"] == "lockstep":
        by_name["recorder_node"].overrides.setdefault("step_period", scenario.control_period)   # -p wins
    values["recorder_node"] = validate(by_name["recorder_node"])
    check_files(scenario, specs, values)
    return specs, scenario


def graph(realtime: bool = False, composed=()) -> dict:
    """The contract edges a run must show in the ROS graph before it starts: without /clock in
    real time, and without the edges between nodes composed into one process (delivered by
    call there, umm_bringup.composition, so they never appear as DDS endpoints)."""
    composed = set(composed)
    out = {}
    for topic, (pub, subs) in GRAPH.items():
        if realtime and topic in ("/clock", "/observer/residual"):   # REALTIME_OVERRIDES: neither is published
            continue
        subs = tuple(s for s in subs if not (pub in composed and s in composed))
        if subs:
            out[topic] = (pub, subs)
    return out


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


def validate(spec: NodeSpec) -> dict:
    """The node's parameter file plus overrides through its package's ``validate_parameters``;
    returns the validated values."""
    section = ros_parameters(spec.params_file, spec.name)
    section.data.update(spec.overrides)
    try:
        module = importlib.import_module(f"{spec.package}.{spec.executable}")
    except ImportError as exc:
        raise ConfigError(spec.params_file, spec.name,
                          f"cannot import {spec.package}.{spec.executable}: {exc}") from None
    validator = getattr(module, "validate_parameters", None)
    if validator is None:
        raise ConfigError(spec.params_file, spec.name, f"{spec.package}.{spec.executable} has no validate_parameters")
    return validator(section) or {}


def check_files(scenario, specs: list, values: dict) -> None:
    """The run's files against each other (what the nodes would find out only once started):
    the arm, every drives file against the arm's joints, the nodes' joint_names, sim_node's
    plant arm, and every event of the scenario. ConfigError naming file and field."""
    from umm_dynamics import load_arm, load_drives

    arm = load_arm(scenario.arm_urdf, scenario.arm_hydro)
    joints = list(arm.joint_names)
    by_name = {s.name: s for s in specs}

    def field(node, key):
        return by_name[node].params_file, f"{node}.ros__parameters.{key}"

    if "controller_node" in values and "sim_node" in values:
        ctrl, sim = values["controller_node"]["command_interface"], values["sim_node"]["command_interface"]
        if ctrl != sim:
            raise ConfigError(*field("sim_node", "command_interface"),
                              f"{sim!r}, but controller_node commands {ctrl!r} "
                              f"({field('controller_node', 'command_interface')[0]}): the simulator's amplifiers "
                              f"must take what the controller sends")

    if "controller_node" in values and "observer_node" in values:
        ctrl, obs = values["controller_node"]["command_interface"], values["observer_node"]["command_interface"]
        if values["observer_node"]["use_drive_commands"] and ctrl != obs:
            raise ConfigError(*field("observer_node", "command_interface"),
                              f"{obs!r}, but controller_node commands {ctrl!r} "
                              f"({field('controller_node', 'command_interface')[0]}): the observer's current "
                              f"prediction must read what the controller sends")

    # the arm idp_node models (the scenario's unless overridden)
    idp = values.get("idp_node", {})
    if idp and (idp["arm_urdf"], idp["arm_hydro"]) != (scenario.arm_urdf, scenario.arm_hydro):
        _same_joints(load_arm(idp["arm_urdf"], idp["arm_hydro"]), joints, *field("idp_node", "arm_urdf"))
    # every drives file: the arm's joints, every parameter given
    load_drives(scenario.drives, joints)
    for node in ("observer_node", "controller_node"):
        p = values.get(node)
        if not p:
            continue
        names = p.get("joint_names") or []
        if names and sorted(names) != sorted(joints):
            f, fl = field(node, "joint_names")
            raise ConfigError(f, fl, f"must name the arm's joints {joints} (from {scenario.arm_urdf}), got {names}")
        if p["drives"] != scenario.drives or names:
            load_drives(p["drives"], names or joints)
    sim = values.get("sim_node", {})
    if sim:
        if sim.get("arm_urdf"):
            _same_joints(load_arm(sim["arm_urdf"], sim["arm_hydro"]), joints, *field("sim_node", "arm_urdf"))
        if sim.get("drives"):
            load_drives(sim["drives"], joints)
        names = sim.get("joint_names") or []
        if names and sorted(names) != sorted(joints):
            f, fl = field("sim_node", "joint_names")
            raise ConfigError(f, fl, f"must name the arm's joints {joints} (from {scenario.arm_urdf}), got {names}")
    check_events(scenario, joints)


def _same_joints(other, joints: list, file: str, fld: str) -> None:
    if sorted(other.joint_names) != sorted(joints):
        raise ConfigError(file, fld, f"the arm {other.source} has joints {list(other.joint_names)}, "
                                     f"the scenario's arm {joints}: they must be the same")


def check_events(scenario, joints: list) -> None:
    """Every event's joints are joints of the arm (``events[k].joints`` in the file's order)."""
    raw = load_yaml(scenario.file).get("events") or []
    for k, ev in enumerate(raw):
        names = ev.get("joints", "all") if isinstance(ev, dict) else "all"
        if names == "all" or names is None:
            continue
        unknown = [j for j in names if j not in joints]
        if unknown:
            raise ConfigError(scenario.file, f"events[{k}].joints",
                              f"unknown joint {unknown[0]!r}: the arm ({scenario.arm_urdf}) has {', '.join(joints)}")
