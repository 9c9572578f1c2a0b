"""Offline replay: a recorded bag's states through the observers (eq. 17) and the detector, as
fast as it goes, into a new bag the report reads (docs/observer.md, "Offline replay").

    python -m umm_observer.replay BAG --out BAG2 [-p K:=20.0 -p g_star:=5000.0 ...] [--overwrite]

No rclpy, no middleware: the states of BAG (``/joint_states``, or ``/drive_states`` with
``use_drive_states``) go, in the order they were recorded, through the same per-state code the
nodes run: ``umm_observer.observer.ObserverBank`` (observer_node) and, when the bag has no
``/idp/torques``, ``umm_dynamics.idp.InverseDynamicsCalculator`` (idp_node) on the bag's
``/joint_states`` and ``/reference_trajectory``. Each state is paired with the P of its own stamp
(lockstep pairing; without one, the newest earlier P, counted as a fallback; zeros before any).
Stamps follow umm_common.stamps as in the node (duplicates and stale states dropped, a new run
restarts the observers).

BAG2 holds every topic of BAG unchanged except ``/observer/disturbance``, ``/observer/residual``
and observer_node's statuses on ``/diagnostics``, which are the replay's (one per state, stamped
with it and logged at the state's receive time; the detector's statuses at every level change
and once at the end); with P computed, ``/idp/torques`` is the replay's too. Beside it: BAG's
``inputs/`` with ``observer_node.yaml`` replaced by the parameters replayed, ``launch.yaml`` (BAG's,
with those parameters and a ``replay`` entry) and ``replay.yaml`` (what was replayed, with what).

Parameters: observer_node's (its ParameterTable, the one validation path; a bad value is a
ConfigError naming the field), by default those BAG was recorded with (its inputs/observer_node.yaml
plus the run's overrides from launch.yaml), so a plain replay reproduces the run; ``-p KEY:=VALUE``
changes one (VALUE read as YAML, as ``ros2 run ... -p`` does). Exit 0, or 2 with one line on
stderr and nothing written when the bag lacks a topic the replay needs, a parameter is bad or
BAG2 exists (without ``--overwrite``).
"""
from __future__ import annotations

import argparse
import bisect
import functools
import gc
import json
import math
import os
import shutil
import sys
import time
from dataclasses import dataclass, field

import numpy as np
import yaml

from umm_common.config import ConfigError, Section, load_yaml, ros_parameters, safe_load
from umm_common.messages import BadMessage, permutation, trajectory_to_arrays
from umm_common.stamps import StampPolicy
from umm_dynamics import load_drives

from umm_bringup.bag import bag_files
from umm_bringup.cdr import JointStateEncoder

from .observer import DriveCommands, ObserverBank
from .observer_node import PARAMETERS, core_params   # the node's table (imports rclpy's module; no node)

NODE = "observer_node"


class topics:
    """The contract's topics as recorded (root namespace; docs/topics.md)."""
    JOINT_STATES, DRIVE_STATES = "/joint_states", "/drive_states"
    IDP_TORQUES, REFERENCE_TRAJECTORY = "/idp/torques", "/reference_trajectory"
    DISTURBANCE, RESIDUAL, DIAGNOSTICS = "/observer/disturbance", "/observer/residual", "/diagnostics"
    DIAGNOSIS_ESTIMATE = "/observer/diagnosis"
    DRIVE_COMMANDS = "/drive_commands"

EXIT_BAD_INPUT = 2
#: the topics the replay writes itself (the input's are not copied)
REPLACED = (topics.DISTURBANCE, topics.DIAGNOSIS_ESTIMATE, topics.RESIDUAL)
JOINT_STATE = "sensor_msgs/msg/JointState"
DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"


class ReplayError(RuntimeError):
    """The bag cannot be replayed (a topic missing, no bag there, the output exists...)."""


@dataclass
class ReplayResult:
    out: str
    states: int = 0              # states processed (estimates written)
    dropped: int = 0             # states dropped (stamp policy, bad message)
    p_fallbacks: int = 0         # states without the P of their own stamp
    nonfinite: int = 0
    p_source: str = ""           # recorded | computed
    commands: dict = field(default_factory=dict)   # DriveCommands counters (use_drive_commands)
    parameters: dict = field(default_factory=dict)
    wall_time: float = 0.0       # s, read + replay + write
    duration: float = 0.0        # s of stamps replayed

    @property
    def real_time_factor(self) -> float:
        return self.duration / max(self.wall_time, 1e-9)


# ------------------------------------------------------------------ parameters
def parse_override(text: str) -> tuple[str, object]:
    """``KEY:=VALUE`` (VALUE as YAML, as rcl reads ``-p``) -> (key, value); ConfigError otherwise."""
    key, sep, raw = text.partition(":=")
    if not sep or not key:
        raise ConfigError("command line", "-p", f"expected KEY:=VALUE (an observer_node parameter), got {text!r}")
    try:
        return key, (safe_load(raw) if raw != "" else "")
    except (yaml.YAMLError, UnicodeError) as exc:
        raise ConfigError("command line", f"-p {key}", f"value is not YAML: {exc}") from None


_Dumper = getattr(yaml, "CSafeDumper", yaml.SafeDumper)


@functools.lru_cache(maxsize=16)
def _load_once(path: str, stamp: tuple):
    with open(path, encoding="utf-8") as f:
        return safe_load(f)


def _load(path: str):
    """A YAML file of the bag, parsed once per replay (launch.yaml and metadata.yaml are read
    twice; the cache is cleared when a replay starts). Do not modify what it returns."""
    st = os.stat(path)
    return _load_once(path, (st.st_mtime_ns, st.st_size))


def _dump(data, f) -> None:
    yaml.dump(data, f, Dumper=_Dumper, sort_keys=False, default_flow_style=False)


def _launch_record(bag: str) -> dict:
    path = os.path.join(bag, "launch.yaml")
    if not os.path.isfile(path):
        return {}
    data = _load(path) or {}
    return data if isinstance(data, dict) else {}


def _recorded_overrides(record: dict) -> dict:
    """observer_node's overrides of the recorded run: launch.yaml ``parameters`` (this launcher),
    else the ``-p key:=value`` of its recorded command line (older records)."""
    entry = (record.get("parameters") or {}).get(NODE)
    if isinstance(entry, dict):
        return dict(entry.get("overrides") or {})
    command = (record.get("commands") or {}).get(NODE, "")
    out = {}
    for part in command.split(" -p ")[1:]:
        key, _, raw = part.split(" ")[0].partition(":=")
        if key:
            out[key] = safe_load(raw) if raw else ""
    return out


def _in_inputs(bag: str, path: str) -> str:
    """A file of the run: its copy in <bag>/inputs/ when there is one (the file as it was)."""
    copy = os.path.join(bag, "inputs", os.path.basename(str(path)))
    return os.path.abspath(copy) if os.path.isfile(copy) else path


def replay_parameters(bag: str, overrides: dict | None = None) -> dict:
    """observer_node's parameters for replaying ``bag``: the recorded ones (inputs/observer_node.yaml,
    else the table's defaults, plus the run's overrides), then ``overrides``, validated by
    observer_node's ParameterTable (ConfigError naming the field)."""
    params_file = os.path.join(bag, "inputs", f"{NODE}.yaml")
    if os.path.isfile(params_file):
        section = ros_parameters(params_file, NODE)
        values = dict(section.data)
    else:
        params_file, values = f"{NODE} defaults", {}
    recorded = _recorded_overrides(_launch_record(bag))
    values.update(recorded)
    values.update(overrides or {})
    if "drives" in values:
        values["drives"] = _in_inputs(bag, values["drives"])
    elif os.path.isdir(os.path.join(bag, "inputs")):
        default = PARAMETERS.defaults()["drives"]
        values["drives"] = _in_inputs(bag, default)
    label = params_file if not overrides else f"{params_file} with -p {', '.join(sorted(overrides))}"
    return PARAMETERS.validate(Section(values, label, f"{NODE}.ros__parameters"))


# ------------------------------------------------------------------ the bag
def _bag_files(bag: str) -> list:
    try:
        return bag_files(bag)
    except FileNotFoundError as exc:
        raise ReplayError(str(exc)) from None


def _custom_data(bag: str) -> dict:
    meta = os.path.join(bag, "metadata.yaml")
    if not os.path.isfile(meta):
        return {}
    info = (_load(meta) or {}).get("rosbag2_bagfile_information") or {}
    return dict(info.get("custom_data") or {})


def read_messages(bag: str):
    """(channels {key: (topic, type, metadata)}, messages [(key, log_time, publish_time, data)] in
    the order they were recorded: the bag's files in order, each front to back; by_topic {topic:
    indices into messages, in that order}). A key is the channel id (one file) or (file, id)."""
    from umm_bringup.bag import BagError, read_raw
    files = _bag_files(bag)
    channels, messages = {}, []
    for f in files:
        try:
            chs, msgs = read_raw(f)
        except (BagError, OSError) as exc:
            raise ReplayError(str(exc)) from None
        if len(files) == 1:
            channels, messages = chs, msgs
            break
        for cid, ch in chs.items():
            channels[(f, cid)] = ch
        messages.extend(((f, cid), lt, pt, data) for cid, lt, pt, data in msgs)
    by_key = {}
    for i, m in enumerate(messages):
        lst = by_key.get(m[0])
        if lst is None:
            lst = by_key[m[0]] = []
        lst.append(i)
    by_topic = {}
    for key, idx in by_key.items():
        by_topic.setdefault(channels[key][0], []).append(idx)
    by_topic = {t: (v[0] if len(v) == 1 else sorted(i for lst in v for i in lst)) for t, v in by_topic.items()}
    return channels, messages, by_topic


# ------------------------------------------------------------------ replay
_FIELDS = {"position": 0, "velocity": 1, "effort": 2}


class _States:
    """JointState bytes -> arrays in joint order (names permutation cached), validated like
    umm_common.messages.joint_state_to_arrays (BadMessage)."""

    def __init__(self, joint_names):
        from umm_bringup.cdr import CdrError, JointStateDecoder
        self.joint_names = list(joint_names)
        self.n = len(joint_names)
        self._decode, self._error = JointStateDecoder().decode, CdrError
        self._perm = {}
        self._names = self._last = None

    def arrays(self, data, fields):
        try:
            stamp, names, *values = self._decode(data)
        except self._error as exc:
            raise BadMessage(str(exc)) from None
        if names is self._names:
            perm = self._last
        else:
            key = tuple(names)
            if key not in self._perm:
                self._perm[key] = permutation(list(names), self.joint_names)     # BadMessage on other names
            perm = self._last = self._perm[key]
            self._names = names
        out = []
        for f in fields:
            a = values[_FIELDS[f]]
            if a.shape[0] != self.n:
                raise BadMessage(f"{f} has {a.shape[0]} values, expected {self.n}")
            if not math.isfinite(sum(a.tolist())) and not np.isfinite(a).all():   # (a finite sum: all are)
                raise BadMessage(f"{f} has non-finite values")
            out.append(a if perm is None else a[perm])
        return stamp, out


@functools.lru_cache(maxsize=1)
def _typestore():
    """rosbags' Jazzy type store (for the few DiagnosticArray and JointTrajectory messages), built
    once: it compiles its (de)serializers on first use."""
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


def _inputs_arm(bag: str):
    """The arm of the run (scenario in inputs/, its URDF and hydrodynamics copied there)."""
    from umm_dynamics import load_arm
    d = os.path.join(bag, "inputs")
    for f in sorted(os.listdir(d)) if os.path.isdir(d) else []:
        if not f.endswith(".yaml"):
            continue
        try:
            data = load_yaml(os.path.join(d, f))
        except Exception:
            continue
        if isinstance(data, dict) and "duration" in data and isinstance(data.get("arm"), dict):
            return load_arm(_in_inputs(bag, data["arm"]["urdf"]), _in_inputs(bag, data["arm"]["hydro"]))
    raise ReplayError(f"{bag}: no /idp/torques in the bag and no arm model in inputs/ (the scenario with its "
                      "URDF and hydrodynamics file) to compute P with")


def _idp_evaluation(bag: str, record: dict) -> str:
    values = {}
    pf = os.path.join(bag, "inputs", "idp_node.yaml")
    if os.path.isfile(pf):
        values.update(ros_parameters(pf, "idp_node").data)
    entry = (record.get("parameters") or {}).get("idp_node")
    if isinstance(entry, dict):
        values.update(entry.get("overrides") or {})
    return str(values.get("evaluation", "measured"))


def replay(bag: str, out: str, overrides: dict | None = None, overwrite: bool = False, log=None) -> ReplayResult:
    """Replay ``bag`` into the new bag ``out`` (see the module's text). ReplayError or ConfigError
    before anything is written when the bag or the parameters cannot be used. The cyclic garbage
    collector is paused meanwhile (tens of thousands of short-lived objects, no cycles: ~10 %)."""
    _load_once.cache_clear()
    enabled = gc.isenabled()
    gc.disable()
    try:
        return _replay(bag, out, overrides, overwrite, log)
    finally:
        if enabled:
            gc.enable()


def _replay(bag, out, overrides, overwrite, log) -> ReplayResult:
    t_start = time.perf_counter()
    bag, out = os.path.normpath(bag), os.path.normpath(out)
    if not os.path.isdir(bag):
        raise ReplayError(f"{bag}: no such bag directory")
    if os.path.abspath(bag) == os.path.abspath(out):
        raise ReplayError(f"--out {out}: is the input bag")
    if os.path.lexists(out) and not overwrite:
        raise ReplayError(f"--out {out}: exists (use --overwrite or another name)")
    p = replay_parameters(bag, overrides)
    drives = load_drives(p["drives"], p["joint_names"] or None)
    joint_names = list(drives.joint_names)
    channels, messages, by_topic = read_messages(bag)
    state_topic = topics.DRIVE_STATES if p["use_drive_states"] else topics.JOINT_STATES
    if not by_topic.get(state_topic):
        raise ReplayError(f"{bag}: no {state_topic} messages in the bag: the replay needs the drive states "
                          f"(observer_node use_drive_states: {str(p['use_drive_states']).lower()})")
    recorded_P = bool(by_topic.get(topics.IDP_TORQUES))
    record = _launch_record(bag)
    if not recorded_P:
        missing = [t for t in (topics.JOINT_STATES, topics.REFERENCE_TRAJECTORY) if not by_topic.get(t)]
        if missing:
            raise ReplayError(f"{bag}: no {topics.IDP_TORQUES} and no {' and no '.join(missing)} in the bag: "
                              f"the replay needs P (recorded {topics.IDP_TORQUES}, or computed from "
                              f"{topics.JOINT_STATES} and {topics.REFERENCE_TRAJECTORY})")
        arm = _inputs_arm(bag)
        if sorted(arm.joint_names) != sorted(joint_names):
            raise ReplayError(f"{bag}: the arm in inputs/ has joints {arm.joint_names}, the drives {joint_names}")
    states = _States(joint_names)
    res = ReplayResult(out=out, p_source="recorded" if recorded_P else "computed", parameters=p)
    enc = JointStateEncoder(joint_names)
    outputs = {}        # message index of a state -> [(topic, publish time, bytes)] written after it

    # pass 1: P by stamp, recorded or computed as idp_node does (its own stamp policy and reference)
    P_by_stamp = {}
    if recorded_P:
        for i in by_topic[topics.IDP_TORQUES]:
            try:
                s_, (P,) = states.arrays(messages[i][3], ("effort",))
            except BadMessage:
                continue
            P_by_stamp[s_] = P
    else:
        _compute_P(arm, _idp_evaluation(bag, record), messages, by_topic, joint_names, P_by_stamp, outputs, enc)
    P_stamps = sorted(P_by_stamp)

    # the drive commands (use_drive_commands), paired as the node pairs them (DriveCommands): by
    # the state a command says it answers, else the newest state recorded before it. Each is
    # held over the whole interval (switch 0, lockstep's model): a bag has no arrival times at
    # the observer (the recorder's receipt stamps are its own), so a real-time run's replay
    # differs from its online estimate there (observer_node's command_transport and switch)
    bank = ObserverBank(drives, *core_params(p))
    commands = DriveCommands(keep=None)
    if bank.use_drive_commands:
        if not by_topic.get(topics.DRIVE_COMMANDS):
            raise ReplayError(f"{bag}: no {topics.DRIVE_COMMANDS} in the bag: use_drive_commands needs them "
                              f"(or -p use_drive_commands:=false)")
        _collect_commands(messages, by_topic, state_topic, states, drives.n, commands)

    # pass 2: the observers, state by state in the order they were recorded
    policy = StampPolicy()
    zeros = np.zeros(drives.n)
    publish_residual = p["publish_residual"]
    from_joint_states = state_topic == topics.JOINT_STATES
    first = last = None
    ts = _typestore()
    for i in by_topic[state_topic]:
        try:
            try:
                s_, (q, v, e) = states.arrays(messages[i][3], ("position", "velocity", "effort"))
            except BadMessage:          # no angle in the state: the observer integrates the speed
                s_, (v, e) = states.arrays(messages[i][3], ("velocity", "effort"))
                q = None
            verdict = policy.check(s_)
        except BadMessage:
            res.dropped += 1
            continue
        if verdict == StampPolicy.NEW_RUN:
            bank.new_run()
        alpha_dot, motor_torque = drives.rotor_state(v, e) if from_joint_states else (v, e)
        P = P_by_stamp.get(s_)
        if P is None:
            res.p_fallbacks += 1
            k = bisect.bisect_left(P_stamps, s_)
            P = P_by_stamp[P_stamps[k - 1]] if k > 0 else zeros
        command = commands.held_before(bank.last_stamp) if bank.use_drive_commands else None
        r = bank.step(s_, alpha_dot, motor_torque, P, q if q is None or not from_joint_states else drives.ip * q,
                      command)
        if r is None:
            continue
        res.states += 1
        if first is None:
            first = s_
        last = s_
        out_i = outputs.get(i)
        if out_i is None:
            out_i = outputs[i] = []
        out_i.append((topics.DISTURBANCE, s_, enc.encode(s_, (), (), r.ip_D_hat)))
        out_i.append((topics.DIAGNOSIS_ESTIMATE, s_, enc.encode(s_, r.ip_estimate_noise, r.bandwidth,
                                                                r.ip_D_diagnosis)))
        if publish_residual and r.residual_finite:
            out_i.append((topics.RESIDUAL, s_, enc.encode(s_, r.residual, r.switching, r.theta)))
        if r.levels_changed:
            out_i.append((topics.DIAGNOSTICS, s_, _diagnostic_bytes(ts, s_, _statuses(bank, joint_names))))
    res.nonfinite = bank.nonfinite
    if bank.use_drive_commands:
        res.commands = commands.counters()
    res.duration = 0.0 if first is None else (last - first) * 1e-9
    final = [] if first is None else [(topics.DIAGNOSTICS, last, _diagnostic_bytes(ts, last, _statuses(
        bank, joint_names, res)))]
    _write(bag, out, channels, messages, outputs, final, recorded_P, p, res, record, overwrite)
    res.wall_time = time.perf_counter() - t_start
    if log is not None:
        log(f"replay: {res.states} states of {bag} ({res.duration:.3f} s, P {res.p_source}) -> {out} in "
            f"{res.wall_time:.3f} s ({res.real_time_factor:.0f}x real time); {res.dropped} dropped, "
            f"{res.p_fallbacks} P fallbacks, {res.nonfinite} non-finite")
    return res


def _collect_commands(messages, by_topic, state_topic, states, n, commands) -> None:
    """Every recorded /drive_commands into ``commands`` (a DriveCommands without a size limit):
    the state it answers from its label, else the newest state recorded before it; a bad one
    (wrong length, non-finite) counted as rejected, as the node does."""
    from umm_common.messages import answered_stamp, float_array_to_vector
    ts = _typestore()
    idx = sorted(list(by_topic[topics.DRIVE_COMMANDS]) + list(by_topic[state_topic]))
    cmd_set = set(by_topic[topics.DRIVE_COMMANDS])
    newest = None
    for i in idx:
        data = messages[i][3]
        if i not in cmd_set:
            try:
                newest, _ = states.arrays(data, ("velocity",))
            except BadMessage:
                pass
            continue
        try:
            msg = ts.deserialize_cdr(data, "std_msgs/msg/Float64MultiArray")
        except Exception:
            commands.add(None, None, newest)
            continue
        try:
            values = float_array_to_vector(msg, n)
        except BadMessage:
            values = None
        commands.add(values, answered_stamp(msg), newest)


def _compute_P(arm, evaluation, messages, by_topic, joint_names, P_by_stamp, outputs, enc) -> None:
    """P of every /joint_states as idp_node computes it (umm_dynamics.idp, its stamp policy, the
    bag's /reference_trajectory), into P_by_stamp, and the /idp/torques messages into outputs. A
    latched reference the recorder logged after the first states was there before them online,
    so the first reference is in force from the first state."""
    from umm_dynamics.idp import InverseDynamicsCalculator
    from umm_dynamics.trajectory import JointReference
    idp = InverseDynamicsCalculator(arm, evaluation)
    names = list(arm.joint_names)
    states = _States(names)
    stamps = StampPolicy()
    ts = _typestore()
    perm = permutation(names, joint_names)
    refs = by_topic[topics.REFERENCE_TRAJECTORY]

    def set_reference(data) -> None:
        msg = ts.deserialize_cdr(bytes(data), "trajectory_msgs/msg/JointTrajectory")
        try:
            t, q, qd, qdd = trajectory_to_arrays(msg, names)
            idp.set_reference(JointReference(names, t, q, qd, qdd),
                              relative=msg.header.stamp.sec == 0 and msg.header.stamp.nanosec == 0)
        except (BadMessage, ValueError):
            pass

    set_reference(messages[refs[0]][3])
    later = list(refs[1:])
    for i in by_topic[topics.JOINT_STATES]:
        while later and later[0] < i:
            set_reference(messages[later.pop(0)][3])
        try:
            s_, (q, qd) = states.arrays(messages[i][3], ("position", "velocity"))
            verdict = stamps.check(s_)
        except BadMessage:
            continue
        if verdict == StampPolicy.NEW_RUN:
            idp.new_run()
        P = idp.step(s_, q.copy(), qd.copy())      # (the compiled kernels take writable arrays)
        if np.isfinite(P).all():
            P_by_stamp[s_] = P if perm is None else P[perm]
            outputs.setdefault(i, []).append((topics.IDP_TORQUES, s_, enc.encode(s_, (), (), P_by_stamp[s_])))


def _statuses(bank: ObserverBank, joint_names, final: ReplayResult | None = None) -> list:
    """observer_node's statuses as (name, level, message, hardware_id, values) (strings as the
    node formats them: umm_common.diagnostics)."""
    from umm_common.diagnostics import _fmt
    out = [(f"{NODE}: {joint}", lvl, text, joint, {k: _fmt(v) for k, v in values.items()})
           for joint, lvl, text, values in bank.joint_statuses(joint_names)]
    if final is not None:
        values = {"published": final.states, "dropped": final.dropped, "p_fallbacks": final.p_fallbacks,
                  "nonfinite": final.nonfinite, "replay": "true"}
        problems = [f"{v} {k}" for k, v in values.items() if k != "published" and k != "replay" and v]
        out.append((f"{NODE}: inputs", 1 if problems else 0, "; ".join(problems) or "ok", "umm_observer",
                    {k: str(v) for k, v in values.items()}))
    return out


def _diagnostic_bytes(ts, stamp: int, statuses) -> bytes:
    T = ts.types
    msg = T["diagnostic_msgs/msg/DiagnosticArray"](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](
            sec=stamp // 1_000_000_000, nanosec=stamp % 1_000_000_000), frame_id=""),
        status=[T["diagnostic_msgs/msg/DiagnosticStatus"](
            level=lvl, name=name, message=text, hardware_id=hw,
            values=[T["diagnostic_msgs/msg/KeyValue"](key=k, value=v) for k, v in values.items()])
            for name, lvl, text, hw, values in statuses])
    return bytes(ts.serialize_cdr(msg, DIAGNOSTIC_ARRAY))


def _observer_diagnostics(ts, data) -> bool:
    """Whether a recorded /diagnostics message is observer_node's (the replay writes its own)."""
    if NODE.encode() not in data:
        return False
    msg = ts.deserialize_cdr(bytes(data), DIAGNOSTIC_ARRAY)
    return bool(msg.status) and all(st.name.split(":")[0].strip().split("/")[-1] == NODE for st in msg.status)


def _write(bag, out, channels, messages, outputs, final, recorded_P, p, res, record, overwrite) -> None:
    """The new bag: the input's messages in their order, each state followed by what the replay
    made of it, the replayed topics (and observer_node's /diagnostics) of the input left out."""
    from umm_bringup.bag import BagWriter, qos_profile
    ts = _typestore()
    replaced = set(REPLACED) | (set() if recorded_P else {topics.IDP_TORQUES})
    skip = {k for k, (topic, _t, _m) in channels.items() if topic in replaced}
    diagnostics = {k for k, (topic, _t, _m) in channels.items() if topic == topics.DIAGNOSTICS}
    meta = {}
    for key, (topic, type_name, m) in channels.items():
        meta.setdefault(topic, (type_name, m))
    if os.path.lexists(out):
        if not overwrite:
            raise ReplayError(f"--out {out}: exists (use --overwrite or another name)")
        shutil.rmtree(out) if os.path.isdir(out) and not os.path.islink(out) else os.remove(out)
    writer = BagWriter(out)
    try:
        new_topics = [topics.DISTURBANCE, topics.DIAGNOSIS_ESTIMATE, topics.RESIDUAL, topics.DIAGNOSTICS,
                      topics.IDP_TORQUES]
        order = list(meta) + [t for t in new_topics if t not in meta]
        for topic in order:
            type_name, m = meta.get(topic, (DIAGNOSTIC_ARRAY if topic == topics.DIAGNOSTICS else JOINT_STATE, {}))
            qos = safe_load(m["offered_qos_profiles"]) if m.get("offered_qos_profiles") else None
            writer.add_topic(topic, type_name, qos or [qos_profile(depth=100)], m.get("topic_type_hash"))
        channel = {k: writer.channel_id(ch[0]) for k, ch in channels.items() if k not in skip}
        new_channel = {t: writer.channel_id(t) for t in new_topics}
        end = messages[-1][1] if messages else 0

        def records():
            get = outputs.get
            for i, (key, lt, pt, data) in enumerate(messages):
                if key not in skip and not (key in diagnostics and _observer_diagnostics(ts, data)):
                    yield channel[key], lt, data, pt
                made = get(i)
                if made is not None:
                    for topic, stamp, payload in made:
                        yield new_channel[topic], lt, payload, stamp
            for topic, stamp, payload in final:
                yield new_channel[topic], end, payload, stamp

        writer.write_records(records())
    finally:
        custom = _custom_data(bag)
        custom.update({"umm.replay_of": os.path.abspath(bag), "umm.replay_parameters": json.dumps(_plain(p))})
        writer.close(custom_data=custom)
    # the configuration beside the bag, as the recorder and the launcher leave it
    src_inputs = os.path.join(bag, "inputs")
    dst_inputs = os.path.join(out, "inputs")
    if os.path.isdir(src_inputs):
        shutil.copytree(src_inputs, dst_inputs, dirs_exist_ok=True)
    os.makedirs(dst_inputs, exist_ok=True)
    params = _plain(p)
    if os.path.isfile(p["drives"]):
        copy = os.path.join(dst_inputs, os.path.basename(p["drives"]))
        if not os.path.exists(copy):
            shutil.copy2(p["drives"], copy)
        params["drives"] = os.path.abspath(copy)
    with open(os.path.join(dst_inputs, f"{NODE}.yaml"), "w", encoding="utf-8") as f:
        f.write(f"# the parameters {NODE} was replayed with (umm_observer.replay of {os.path.abspath(bag)})\n")
        _dump({NODE: {"ros__parameters": params}}, f)
    how = {"of": os.path.abspath(bag), "p_source": res.p_source, "states": res.states, "dropped": res.dropped,
           "p_fallbacks": res.p_fallbacks, "nonfinite": res.nonfinite, **res.commands}
    launch = dict(record)
    launch.setdefault("parameters", {})
    launch["parameters"] = dict(launch["parameters"] or {})
    launch["parameters"][NODE] = {"params_file": os.path.join(os.path.abspath(dst_inputs), f"{NODE}.yaml"),
                                  "overrides": {}}
    launch["replay"] = how
    with open(os.path.join(out, "launch.yaml"), "w", encoding="utf-8") as f:
        _dump(launch, f)
    with open(os.path.join(out, "replay.yaml"), "w", encoding="utf-8") as f:
        _dump({**how, "parameters": params}, f)


def _plain(p: dict) -> dict:
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in p.items()}


# ------------------------------------------------------------------ command line
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="replay", description=__doc__.split("\n\n")[0])
    ap.add_argument("bag", help="the recorded bag directory")
    ap.add_argument("--out", required=True, help="the new bag directory")
    ap.add_argument("-p", "--param", action="append", default=[], metavar="KEY:=VALUE",
                    help="an observer_node parameter, e.g. -p g_star:=5000.0 (default: the recorded ones)")
    ap.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    try:
        overrides = dict(parse_override(t) for t in a.param)
        replay(a.bag, a.out, overrides, a.overwrite, log=None if a.quiet else print)
    except (ReplayError, ConfigError) as exc:
        print(f"replay: {exc} (nothing written)", file=sys.stderr)
        return EXIT_BAD_INPUT
    return 0


if __name__ == "__main__":
    sys.exit(main())
