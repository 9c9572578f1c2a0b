"""Messages <-> arrays, shared by every umm node (imports message types, not rclpy).

Every conversion validates: a message with the wrong joint names, wrong array lengths or
non-finite values raises :class:`BadMessage`; nodes catch it, count it and drop the message.
"""
from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from .trajectory import JointReference

OK, WARN, ERROR, STALE = (bytes([0]), bytes([1]), bytes([2]), bytes([3]))


class BadMessage(ValueError):
    """A message that cannot be used; the text says why."""


def stamp_to_ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(ns: int) -> Time:
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def seconds_to_ns(t: float) -> int:
    """Sim seconds to integer nanoseconds (rounded: k * 1 ms stays exact)."""
    return int(round(t * 1e9))


def _permutation(names, joint_names) -> np.ndarray | None:
    names = list(names)
    if names == joint_names:
        return None
    if sorted(names) != sorted(joint_names):
        raise BadMessage(f"joint names {names} do not match the expected {joint_names}")
    return np.array([names.index(j) for j in joint_names])


def joint_state_to_arrays(msg: JointState, joint_names: list, fields=("position", "velocity", "effort")):
    """(stamp_ns, {field: array in joint_names order}) from a JointState; BadMessage on any
    mismatch. Only the listed ``fields`` are required (and checked finite)."""
    n = len(joint_names)
    perm = _permutation(msg.name, joint_names)
    out = {}
    for f in fields:
        arr = np.asarray(getattr(msg, f), dtype=float)
        if arr.shape != (n,):
            raise BadMessage(f"{f} has {arr.shape[0] if arr.ndim else 0} values, expected {n}")
        if not np.all(np.isfinite(arr)):
            raise BadMessage(f"{f} has non-finite values")
        out[f] = arr if perm is None else arr[perm]
    return stamp_to_ns(msg.header.stamp), out


def arrays_to_joint_state(stamp_ns: int, joint_names, position=None, velocity=None, effort=None,
                          frame_id: str = "") -> JointState:
    msg = JointState()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.header.frame_id = frame_id
    msg.name = list(joint_names)
    if position is not None:
        msg.position = [float(x) for x in position]
    if velocity is not None:
        msg.velocity = [float(x) for x in velocity]
    if effort is not None:
        msg.effort = [float(x) for x in effort]
    return msg


def float_array(values, label: str = "") -> Float64MultiArray:
    msg = Float64MultiArray()
    vals = [float(x) for x in values]
    msg.layout.dim = [MultiArrayDimension(label=label, size=len(vals), stride=len(vals))]
    msg.data = vals
    return msg


def float_array_to_vector(msg: Float64MultiArray, n: int) -> np.ndarray:
    """The ``data`` of a command of exactly ``n`` finite values, else BadMessage."""
    arr = np.asarray(msg.data, dtype=float)
    if arr.shape != (n,):
        raise BadMessage(f"expected {n} values, got {arr.shape[0] if arr.ndim else 0}")
    if not np.all(np.isfinite(arr)):
        raise BadMessage("non-finite values")
    return arr


def reference_to_msg(ref: JointReference, stamp_ns: int = 0) -> JointTrajectory:
    msg = JointTrajectory()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.joint_names = list(ref.joint_names)
    pts = []
    for k in range(len(ref.t)):
        p = JointTrajectoryPoint()
        p.positions = ref.q[k].tolist()
        p.velocities = ref.qd[k].tolist()
        p.accelerations = ref.qdd[k].tolist()
        ns = seconds_to_ns(float(ref.t[k]))
        p.time_from_start.sec = ns // 1_000_000_000
        p.time_from_start.nanosec = ns % 1_000_000_000
        pts.append(p)
    msg.points = pts
    return msg


def msg_to_reference(msg: JointTrajectory, joint_names: list) -> JointReference:
    """A JointReference on the clock of the states: t = header.stamp + time_from_start."""
    perm = _permutation(msg.joint_names, joint_names)
    if not msg.points:
        raise BadMessage("trajectory has no points")
    n = len(joint_names)
    t0 = stamp_to_ns(msg.header.stamp) * 1e-9
    m = len(msg.points)
    t = np.empty(m)
    q = np.empty((m, n))
    qd = np.zeros((m, n))
    qdd = np.zeros((m, n))
    for k, p in enumerate(msg.points):
        if len(p.positions) != n:
            raise BadMessage(f"point {k}: {len(p.positions)} positions, expected {n}")
        t[k] = t0 + p.time_from_start.sec + p.time_from_start.nanosec * 1e-9
        q[k] = p.positions
        if len(p.velocities) == n:
            qd[k] = p.velocities
        elif len(p.velocities):
            raise BadMessage(f"point {k}: {len(p.velocities)} velocities, expected {n} or none")
        if len(p.accelerations) == n:
            qdd[k] = p.accelerations
        elif len(p.accelerations):
            raise BadMessage(f"point {k}: {len(p.accelerations)} accelerations, expected {n} or none")
    if perm is not None:
        q, qd, qdd = q[:, perm], qd[:, perm], qdd[:, perm]
    try:
        return JointReference(joint_names, t, q, qd, qdd)
    except ValueError as exc:
        raise BadMessage(str(exc)) from None


def diagnostic_status(node_name: str, task: str, level: bytes, message: str, hardware_id: str = "",
                      values: dict | None = None) -> DiagnosticStatus:
    st = DiagnosticStatus()
    st.level = level
    st.name = f"{node_name}: {task}"
    st.message = message
    st.hardware_id = hardware_id or node_name
    st.values = [KeyValue(key=str(k), value=_fmt(v)) for k, v in (values or {}).items()]
    return st


def diagnostic_array(stamp_ns: int, statuses) -> DiagnosticArray:
    msg = DiagnosticArray()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.status = list(statuses)
    return msg


def _fmt(v) -> str:
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else str(v)
    return str(v)
