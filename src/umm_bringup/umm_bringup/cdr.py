"""sensor_msgs/msg/JointState <-> CDR bytes without rclpy, fast (offline tools: umm_observer.replay
and the report's bag reader; the composed recorder: :func:`serialize`), std_msgs/msg/Float64MultiArray
too.

The byte layout is the one rmw_fastrtps puts on the wire and the recorder writes into bags
(little-endian CDR, encapsulation header ``00 01 00 00``, alignment counted from the end of
that header): header.stamp (int32 sec, uint32 nanosec), header.frame_id (uint32 length with
the NUL, bytes, NUL), name (uint32 count, then per name: align 4, uint32 length, bytes, NUL),
then position, velocity, effort (each: align 4, uint32 count, align 8 when not empty, float64
values). Checked byte for byte against the bags' recorded messages and against rosbags'
serializer (test_cdr.py). A generic decoder costs ~25 us a message; this one ~3 us.
"""
from __future__ import annotations

import array
import struct

import numpy as np

ENCAPSULATION = b"\x00\x01\x00\x00"
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_DIM = struct.Struct("<II")


class CdrError(ValueError):
    """Bytes that are not a little-endian CDR JointState."""


def _pad(pos: int, align: int) -> int:
    return (-pos) % align


def decode_joint_state(data: bytes):
    """(stamp_ns, names, position, velocity, effort) of a JointState's CDR bytes; the arrays are
    float64 NumPy arrays (copies, writable). CdrError when the bytes are not one."""
    try:
        if data[1] != 1:
            raise CdrError("not little-endian CDR")
        sec, nsec = _STAMP.unpack_from(data, 4)
        p = 12
        (length,) = _U32.unpack_from(data, p)
        p += 4 + length
        p += _pad(p - 4, 4)
        (count,) = _U32.unpack_from(data, p)
        p += 4
        names = []
        for _ in range(count):
            p += _pad(p - 4, 4)
            (length,) = _U32.unpack_from(data, p)
            names.append(bytes(data[p + 4:p + 3 + length]).decode("utf-8"))
            p += 4 + length
        arrays = []
        for _ in range(3):
            p += _pad(p - 4, 4)
            (count,) = _U32.unpack_from(data, p)
            p += 4
            if count:
                p += _pad(p - 4, 8)
            if p + 8 * count > len(data):
                raise CdrError("truncated")
            arrays.append(np.frombuffer(data, dtype="<f8", count=count, offset=p).copy())
            p += 8 * count
    except (struct.error, IndexError, UnicodeDecodeError) as exc:
        raise CdrError(f"not a JointState: {exc}") from None
    return sec * 1_000_000_000 + nsec, names, arrays[0], arrays[1], arrays[2]


class JointStateDecoder:
    """decode_joint_state with the layout of the last message remembered: a message of the
    same length whose frame id and names are the same bytes as the previous one's (every
    message of a topic, in practice) is read from the known offsets without parsing it again.
    Its names are a tuple (the same object while the layout holds), its arrays read-only views
    of ``data`` (copy one before writing to it, or before handing it to a compiled kernel that
    needs writable arrays)."""

    def __init__(self):
        self._prefix = None
        self._length = -1
        self._names = None
        self._layout = ()

    def decode(self, data: bytes):
        if len(data) == self._length and data[12:self._names_end] == self._prefix:
            sec, nsec = _STAMP.unpack_from(data, 4)
            frombuffer = np.frombuffer
            a, b, c = [frombuffer(data, "<f8", count, offset) for offset, count in self._layout]
            return sec * 1_000_000_000 + nsec, self._names, a, b, c
        out = decode_joint_state(data)
        self._names = tuple(out[1])
        self._names_end = _names_end(data)
        self._prefix = bytes(data[12:self._names_end])
        self._length = len(data)
        layout, p = [], self._names_end
        for arr in out[2:]:
            p += _pad(p - 4, 4) + 4
            if arr.size:
                p += _pad(p - 4, 8)
            layout.append((p, arr.size))
            p += 8 * arr.size
        self._layout = tuple(layout)
        return (out[0], self._names) + tuple(out[2:])


def decode_float64_multi_array(data: bytes):
    """(labels of layout.dim, data) of a std_msgs/Float64MultiArray's CDR bytes (the layout
    :func:`encode_float64_multi_array_msg` writes); data a read-only float64 view of ``data``.
    CdrError when the bytes are not one."""
    try:
        if data[1] != 1:
            raise CdrError("not little-endian CDR")
        (ndim,) = _U32.unpack_from(data, 4)
        p, labels = 8, []
        for _ in range(ndim):
            p += _pad(p - 4, 4)
            (length,) = _U32.unpack_from(data, p)
            labels.append(bytes(data[p + 4:p + 3 + length]).decode("utf-8"))
            p += 4 + length
            p += _pad(p - 4, 4) + 8          # size, stride
        p += _pad(p - 4, 4)
        _offset, count = _DIM.unpack_from(data, p)
        p += 8
        if count:
            p += _pad(p - 4, 8)
        if p + 8 * count > len(data):
            raise CdrError("truncated")
        return labels, np.frombuffer(data, dtype="<f8", count=count, offset=p)
    except (struct.error, IndexError, UnicodeDecodeError) as exc:
        raise CdrError(f"not a Float64MultiArray: {exc}") from None


def _names_end(data: bytes) -> int:
    """The offset after the names of a JointState's CDR bytes (where position's count is)."""
    p = 12
    (length,) = _U32.unpack_from(data, p)
    p += 4 + length
    p += _pad(p - 4, 4)
    (count,) = _U32.unpack_from(data, p)
    p += 4
    for _ in range(count):
        p += _pad(p - 4, 4)
        (length,) = _U32.unpack_from(data, p)
        p += 4 + length
    return p


class JointStateEncoder:
    """CDR bytes of JointStates with fixed joint names and frame id (the prefix after the
    stamp is built once)."""

    def __init__(self, names, frame_id: str = ""):
        out = bytearray()
        fid = frame_id.encode("utf-8") + b"\x00"
        out += _U32.pack(len(fid)) + fid
        out += b"\x00" * _pad(8 + len(out), 4)
        out += _U32.pack(len(names))
        for n in names:
            out += b"\x00" * _pad(8 + len(out), 4)
            b = n.encode("utf-8") + b"\x00"
            out += _U32.pack(len(b)) + b
        self._prefix = bytes(out)
        self._start = 8 + len(out)      # offset (after the encapsulation header) of position's count
        self._structs = {}

    def _struct(self, sizes) -> struct.Struct:
        """The whole message as one struct format, for these array lengths (explicit padding)."""
        fmt = ["<4siI", f"{len(self._prefix)}s"]
        p = self._start
        for n in sizes:
            pad = _pad(p, 4)
            fmt.append("x" * pad + "I")
            p += pad + 4
            if n:
                pad = _pad(p, 8)
                fmt.append("x" * pad + f"{n}d")
                p += pad + 8 * n
        return struct.Struct("".join(fmt))

    def encode(self, stamp_ns: int, position=(), velocity=(), effort=()) -> bytes:
        arrays = [a.tolist() if type(a) is array.array or (type(a) is np.ndarray and a.ndim == 1)
                  else np.asarray(a, dtype=float).ravel().tolist() for a in (position, velocity, effort)]
        sizes = (len(arrays[0]), len(arrays[1]), len(arrays[2]))
        s = self._structs.get(sizes)
        if s is None:
            s = self._structs[sizes] = self._struct(sizes)
        return s.pack(ENCAPSULATION, stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000, self._prefix,
                      sizes[0], *arrays[0], sizes[1], *arrays[1], sizes[2], *arrays[2])


_JOINT_STATE_ENCODERS = {}      # (names, frame_id) -> JointStateEncoder


def encode_joint_state_msg(msg) -> bytes:
    """The CDR bytes of a JointState message object (what rclpy's serialize_message gives, but for
    the padding bytes, which rclpy leaves unset): ~2.5x faster, an encoder kept per names and
    frame id."""
    key = (tuple(msg.name), msg.header.frame_id)
    enc = _JOINT_STATE_ENCODERS.get(key)
    if enc is None:
        if len(_JOINT_STATE_ENCODERS) > 256:
            _JOINT_STATE_ENCODERS.clear()
        enc = _JOINT_STATE_ENCODERS[key] = JointStateEncoder(*key)
    st = msg.header.stamp
    return enc.encode(st.sec * 1_000_000_000 + st.nanosec, msg.position, msg.velocity, msg.effort)


def encode_float64_multi_array_msg(msg) -> bytes:
    """The CDR bytes of a std_msgs/Float64MultiArray message object: layout.dim (uint32 count,
    per dim: align 4, label as a string, uint32 size, uint32 stride), layout.data_offset (uint32),
    data (align 4, uint32 count, align 8 when not empty, float64 values)."""
    out = bytearray(ENCAPSULATION)
    dims = msg.layout.dim
    out += _U32.pack(len(dims))
    for d in dims:
        out += b"\x00" * _pad(len(out) - 4, 4)
        b = d.label.encode("utf-8") + b"\x00"
        out += _U32.pack(len(b)) + b
        out += b"\x00" * _pad(len(out) - 4, 4)
        out += _DIM.pack(d.size, d.stride)
    out += b"\x00" * _pad(len(out) - 4, 4)
    data = msg.data
    out += _DIM.pack(msg.layout.data_offset, len(data))
    if len(data):
        out += b"\x00" * _pad(len(out) - 4, 8)
        out += data.tobytes() if type(data) is array.array else np.asarray(data, dtype="<f8").tobytes()
    return bytes(out)


def serialize(msg) -> bytes:
    """CDR bytes of a message object: the fast encoders above for JointState and
    Float64MultiArray, rclpy's serialize_message for any other type."""
    name = type(msg).__name__
    if name == "JointState" and type(msg).__module__.startswith("sensor_msgs"):
        return encode_joint_state_msg(msg)
    if name == "Float64MultiArray" and type(msg).__module__.startswith("std_msgs"):
        return encode_float64_multi_array_msg(msg)
    from rclpy.serialization import serialize_message
    return serialize_message(msg)
