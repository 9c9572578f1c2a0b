"""Messages <-> arrays, shared by every umm node (imports message types, not rclpy).

Every conversion validates: a message with the wrong joint names, wrong array lengths or
non-finite values raises :class:`BadMessage`; nodes catch it, count it and drop the message.
Joint-name reordering (a JointState's names in any order) is defined here once.
"""
from __future__ import annotations

import array
import math

import numpy as np
from builtin_interfaces.msg import Time
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, Header, MultiArrayDimension, MultiArrayLayout
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from .config import all_finite



class BadMessage(ValueError):
    """A message that cannot be used; the text says why."""


def stamp_to_ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(ns: int) -> Time:
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def seconds_to_ns(t: float) -> int:
    """Sim seconds to integer nanoseconds (rounded: k * 1 ms stays exact)."""
    return int(round(t * 1e9))


def epoch_seconds_to_ns(t: float) -> int:
    """ROS time ``t`` s (an epoch time, ~1.8e9 s) to integer nanoseconds, its whole seconds and
    its fraction converted apart (t * 1e9 in a double is ~256 ns off at that size)."""
    whole = math.floor(t)
    return int(whole) * 1_000_000_000 + int(round((t - whole) * 1e9))


def permutation(names, joint_names) -> np.ndarray | None:
    """Indices that put ``names`` into ``joint_names`` order (None: already in order);
    BadMessage when they are not the same set."""
    names = list(names)
    if names == joint_names:
        return None
    if sorted(names) != sorted(joint_names):
        raise BadMessage(f"joint names {names} do not match the expected {joint_names}")
    return np.array([names.index(j) for j in joint_names])


def joint_state_to_arrays(msg: JointState, joint_names: list, fields=("position", "velocity", "effort")):
    """(stamp_ns, {field: array in joint_names order}) from a JointState; BadMessage on any
    mismatch. Only the listed ``fields`` are required (and checked finite). Per state on every
    node: the checks run on the message's own array.array (math.isfinite per value is ~4x
    cheaper than numpy's on 3 values)."""
    n = len(joint_names)
    names = msg.name
    perm = None if names == joint_names else permutation(names, joint_names)
    out = {}
    for f in fields:
        raw = getattr(msg, f)
        if len(raw) != n:
            raise BadMessage(f"{f} has {len(raw)} values, expected {n}")
        if not all_finite(raw):
            raise BadMessage(f"{f} has non-finite values")
        arr = np.asarray(raw, dtype=float)
        out[f] = arr if perm is None else arr[perm]
    return stamp_to_ns(msg.header.stamp), out


def doubles(values) -> array.array:
    """A float64 vector as the array.array('d') rclpy keeps sequence<double> fields in:
    assigned to a message field without a per-element check."""
    a = array.array("d")
    a.frombytes(np.ascontiguousarray(values, dtype=float).tobytes())
    return a


#: the per-state messages are built field by field into the rosidl-generated slots (``_sec``,
#: ``_header``, ..., ``_check_fields`` False, as the constructor sets it by default): ~3 us a
#: JointState against ~13 us through the constructor and setters (the constructor alone builds
#: a Header, a Time and four sequences, and each setter converts or copies its value). Used
#: where the generated classes have exactly the slots filled here (Jazzy's generator); else the
#: constructors. test_messages checks both give equal messages, also through a CDR round trip.
_SLOTS = {Time: ("_sec", "_nanosec"), Header: ("_stamp", "_frame_id"),
          JointState: ("_header", "_name", "_position", "_velocity", "_effort"),
          Float64MultiArray: ("_layout", "_data"), MultiArrayLayout: ("_dim", "_data_offset"),
          MultiArrayDimension: ("_label", "_size", "_stride")}
_FAST = all(sorted(cls.__slots__) == sorted(slots + ("_check_fields",)) for cls, slots in _SLOTS.items())


def _blank(cls):
    msg = cls.__new__(cls)
    msg._check_fields = False
    return msg


def _stamp_header(stamp_ns: int, frame_id: str) -> Header:
    t = _blank(Time)
    t._sec = int(stamp_ns // 1_000_000_000)
    t._nanosec = int(stamp_ns % 1_000_000_000)
    h = _blank(Header)
    h._stamp = t
    h._frame_id = frame_id
    return h


def arrays_to_joint_state(stamp_ns: int, joint_names, position=None, velocity=None, effort=None,
                          frame_id: str = "") -> JointState:
    if not _FAST:
        msg = JointState()
        msg.header.stamp = ns_to_stamp(stamp_ns)
        msg.header.frame_id = frame_id
        msg.name = list(joint_names)
        if position is not None:
            msg.position = doubles(position)
        if velocity is not None:
            msg.velocity = doubles(velocity)
        if effort is not None:
            msg.effort = doubles(effort)
        return msg
    msg = _blank(JointState)
    msg._header = _stamp_header(stamp_ns, str(frame_id))
    msg._name = [str(j) for j in joint_names]
    msg._position = doubles(position) if position is not None else array.array("d")
    msg._velocity = doubles(velocity) if velocity is not None else array.array("d")
    msg._effort = doubles(effort) if effort is not None else array.array("d")
    return msg


def float_array(values, label: str = "") -> Float64MultiArray:
    vals = doubles(values)
    if not _FAST:
        msg = Float64MultiArray()
        msg.layout.dim = [MultiArrayDimension(label=label, size=len(vals), stride=len(vals))]
        msg.data = vals
        return msg
    dim = _blank(MultiArrayDimension)
    dim._label, dim._size, dim._stride = str(label), len(vals), len(vals)
    layout = _blank(MultiArrayLayout)
    layout._dim, layout._data_offset = [dim], 0
    msg = _blank(Float64MultiArray)
    msg._layout, msg._data = layout, vals
    return msg


#: ``layout.dim[0].label`` of a command that says which state it answers: "u <stamp ns>"
#: (Float64MultiArray has no header; a drive stack that ignores the label loses nothing)
COMMAND_LABEL = "u"


def command_label(stamp_ns: int) -> str:
    return f"{COMMAND_LABEL} {int(stamp_ns)}"


def answered_stamp(msg: Float64MultiArray) -> int | None:
    """The state stamp a command carries in its label (command_label), else None."""
    dims = msg.layout.dim
    if not dims:
        return None
    head, _sep, tail = dims[0].label.partition(" ")
    if head != COMMAND_LABEL or not tail.isdigit():
        return None
    return int(tail)


def float_array_to_vector(msg: Float64MultiArray, n: int) -> np.ndarray:
    """The ``data`` of a command of exactly ``n`` finite values, else BadMessage."""
    raw = msg.data
    if len(raw) != n:
        raise BadMessage(f"expected {n} values, got {len(raw)}")
    if not all_finite(raw):
        raise BadMessage("non-finite values")
    return np.array(raw, dtype=float)


def reference_to_msg(ref, stamp_ns: int = 0) -> JointTrajectory:
    """A /reference_trajectory message from a JointReference (t relative to ``stamp_ns``)."""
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


def trajectory_to_arrays(msg: JointTrajectory, joint_names: list):
    """(t, q, qd, qdd) of a /reference_trajectory on the clock of the states:
    t = header.stamp + time_from_start; BadMessage on any mismatch. The caller builds its
    ``umm_dynamics.trajectory.JointReference`` from them."""
    perm = permutation(msg.joint_names, joint_names)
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
    if not (np.isfinite(t).all() and np.isfinite(q).all() and np.isfinite(qd).all()
            and np.isfinite(qdd).all()):
        raise BadMessage("trajectory has non-finite values")
    if m > 1 and not np.all(np.diff(t) > 0):
        raise BadMessage("trajectory times must be strictly increasing")
    return t, q, qd, qdd
