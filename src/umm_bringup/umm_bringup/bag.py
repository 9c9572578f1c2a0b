"""A rosbag2-compatible MCAP bag writer (rosbag2 storage version 9, Jazzy). No rclpy.

Format: docs/recording.md and ../shared/notes/ros2-compat.md. A bag is a directory
``NAME/`` with ``NAME_0.mcap`` and ``metadata.yaml`` (written on close)::

    with BagWriter("bags/run1") as bag:
        bag.add_topic("/joint_states", "sensor_msgs/msg/JointState", [qos_profile()])
        bag.write("/joint_states", cdr_bytes, log_time=t_ns, publish_time=t_ns)

Chunks (768 KiB, uncompressed, as rosbag2) go to the file as soon as they fill, written
unbuffered, so a killed recorder leaves a file readable up to its last chunk;
:func:`reindex` (``reindex_bag BAG_DIR``, :mod:`umm_bringup.reindex`) then rebuilds the file's
summary and ``metadata.yaml`` from what the file holds.
"""
from __future__ import annotations

import importlib.util
import json
import os
import re
import struct
import sys
from collections import OrderedDict

import yaml

from umm_common.config import safe_load

from .mcap_writer import McapWriter

PROFILE = "ros2"
LIBRARY = "umm_bringup.bag (rosbag2 mcap, storage version 9)"
#: bytes of messages per chunk: closing one (joining, CRC, index, one write) is work on the
#: recording thread in proportion to its size; 64 KiB keeps it near 0.1 ms, where rosbag2's
#: 768 KiB took ~1-2 ms, a missed period of a composed 1 kHz loop every ~0.6 s (measured)
CHUNK_SIZE = 64 * 1024
DISTRO = "jazzy"
INFINITE = {"sec": 9223372036, "nsec": 854775807}
BUILTIN_TYPES = {
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string", "wstring",
}
_FIELD_TYPE = re.compile(r"^\s*(?:([A-Za-z0-9_]+)/)?([A-Za-z0-9_]+)")


class BagError(RuntimeError):
    """A bag cannot be written (unknown type, missing .msg file, topic not added...)."""


# ---------------------------------------------------------------- message definitions
def share_dirs(package: str) -> list[str]:
    """Candidate ``share/<package>`` directories: every AMENT_PREFIX_PATH prefix, the Python
    environment's prefix (pip wheels install there) and the prefix above the package's module."""
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes += [sys.prefix]
    try:
        spec = importlib.util.find_spec(package)
    except (ImportError, ValueError):
        spec = None
    if spec is not None and spec.origin:
        # <prefix>/lib/pythonX.Y/site-packages/<pkg>/__init__.py -> <prefix>
        prefixes.append(os.path.normpath(os.path.join(os.path.dirname(spec.origin), *[".."] * 4)))
    out = []
    for p in prefixes:
        d = os.path.join(p, "share", package)
        if os.path.isdir(d) and d not in out:
            out.append(d)
    return out


def _split_type(type_name: str) -> tuple[str, str, str]:
    """'sensor_msgs/msg/JointState' or 'sensor_msgs/JointState' -> (pkg, 'msg', name)."""
    parts = type_name.split("/")
    if len(parts) == 3:
        return parts[0], parts[1], parts[2]
    if len(parts) == 2:
        return parts[0], "msg", parts[1]
    raise BagError(f"type name must be pkg/msg/Name, got {type_name!r}")


def _interface_file(type_name: str, ext: str) -> str:
    pkg, sub, name = _split_type(type_name)
    for d in share_dirs(pkg):
        path = os.path.join(d, sub, name + ext)
        if os.path.isfile(path):
            return path
    raise BagError(f"{type_name}: no {sub}/{name}{ext} in any share/{pkg} "
                   "(AMENT_PREFIX_PATH, the Python prefix); is the message package installed?")


def msg_text(type_name: str) -> str:
    """The .msg text of a type, verbatim."""
    with open(_interface_file(type_name, ".msg"), encoding="utf-8") as f:
        return f.read()


def msg_dependencies(text: str, package: str) -> list[str]:
    """The non-builtin field types of a .msg text as ``pkg/Type``, sorted, unique (an
    unqualified type is of the same package; ``Header`` is std_msgs/Header)."""
    deps = set()
    for line in text.splitlines():
        line = line.split("#", 1)[0]
        m = _FIELD_TYPE.match(line)
        if not m or not line.strip():
            continue
        pkg, name = m.group(1), m.group(2)
        if pkg is None and name in BUILTIN_TYPES:
            continue
        rest = line[m.end():]
        if pkg is None and rest.startswith("<="):   # bounded string: string<=10
            continue
        if pkg is None:
            pkg = "std_msgs" if name == "Header" else package
        deps.add(f"{pkg}/{name}")
    return sorted(deps)


def message_definition(type_name: str) -> str:
    """The ros2msg schema of a type as rosbag2 writes it: its .msg text, then every dependency
    not yet seen, depth first in sorted order, each after an 80 '=' delimiter and ``MSG: pkg/Type``."""
    pkg, _, _ = _split_type(type_name)
    root = msg_text(type_name)
    seen: set[str] = set()
    parts = [root]

    def visit(text: str, package: str) -> None:
        for dep in msg_dependencies(text, package):
            if dep in seen:
                continue
            seen.add(dep)
            dep_text = msg_text(dep)
            parts.append("\n" + "=" * 80 + "\n" + "MSG: " + dep + "\n" + dep_text)
            visit(dep_text, dep.split("/")[0])

    visit(root, pkg)
    return "".join(parts)


def starts_with_stamp(type_name: str) -> bool:
    """True when the type's first field is a std_msgs/Header or a builtin_interfaces/Time
    (so its CDR bytes 4..12 are the source stamp: see :func:`cdr_stamp`)."""
    pkg = _split_type(type_name)[0]
    for line in msg_text(type_name).splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        if "=" in line:
            continue   # a constant, not a field
        first = line.split()[0]
        if "/" not in first:
            first = ("std_msgs/" if first == "Header" else pkg + "/") + first
        return first in ("std_msgs/Header", "builtin_interfaces/Time")
    return False


def cdr_stamp(data: bytes, default: int) -> int:
    """The leading Time (sec int32, nanosec uint32) of a CDR message as ns; ``default`` when
    the bytes are too short or not little-endian CDR."""
    if len(data) < 12 or data[1] != 1:
        return default
    sec, nsec = struct.unpack_from("<iI", data, 4)
    return sec * 1_000_000_000 + nsec


def type_hash(type_name: str) -> str:
    """``RIHS01_<hex>`` of a type from its type-description JSON (as rosidl generates it)."""
    try:
        path = _interface_file(type_name, ".json")
    except BagError:
        return ""
    with open(path, encoding="utf-8") as f:
        data = json.load(f)
    pkg, sub, name = _split_type(type_name)
    full = f"{pkg}/{sub}/{name}"
    for entry in data.get("type_hashes", []):
        if entry.get("type_name") == full:
            return entry.get("hash_string", "")
    return ""


# ---------------------------------------------------------------- QoS
def qos_profile(history: str = "keep_last", depth: int = 10, reliability: str = "reliable",
                durability: str = "volatile", deadline=None, lifespan=None,
                liveliness: str = "automatic", liveliness_lease_duration=None,
                avoid_ros_namespace_conventions: bool = False) -> dict:
    """One offered QoS profile in rosbag2's key order (durations {sec, nsec}, None = infinite)."""
    return OrderedDict([
        ("history", history), ("depth", int(depth)), ("reliability", reliability),
        ("durability", durability), ("deadline", dict(deadline or INFINITE)),
        ("lifespan", dict(lifespan or INFINITE)), ("liveliness", liveliness),
        ("liveliness_lease_duration", dict(liveliness_lease_duration or INFINITE)),
        ("avoid_ros_namespace_conventions", bool(avoid_ros_namespace_conventions)),
    ])


class _OrderedDumper(getattr(yaml, "CSafeDumper", yaml.SafeDumper)):
    """Mappings in insertion order; libyaml's emitter when PyYAML has it (the same text as the
    Python emitter's for these mappings, checked on the bags here, ~6x faster)."""


_OrderedDumper.add_representer(
    OrderedDict, lambda d, data: d.represent_mapping("tag:yaml.org,2002:map", data.items()))


def _dump(data) -> str:
    return yaml.dump(data, Dumper=_OrderedDumper, sort_keys=False, default_flow_style=False)


def qos_yaml(profiles: list) -> str:
    """The ``offered_qos_profiles`` channel metadata text: a YAML list, one entry per publisher."""
    return _dump([OrderedDict(p) for p in profiles]) if profiles else "[]\n"


# ---------------------------------------------------------------- the writer
class _UnbufferedFile:
    """What mcap's Writer needs of a stream: every write goes straight to the OS, so a
    SIGKILL after a chunk was written leaves the chunk on disk."""

    def __init__(self, path: str):
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self._pos = 0

    def write(self, data) -> int:
        view = memoryview(data)
        while view:
            n = os.write(self._fd, view)
            view = view[n:]
            self._pos += n
        return len(data)

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        pass

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


class _Topic:
    __slots__ = ("name", "type", "qos", "hash", "channel", "count")

    def __init__(self, name, type_name, qos, hash_, channel):
        self.name, self.type, self.qos, self.hash, self.channel = name, type_name, qos, hash_, channel
        self.count = 0


class BagWriter:
    """Writes one rosbag2 MCAP bag directory. Not thread-safe (one writer thread)."""

    def __init__(self, directory: str, chunk_size: int = CHUNK_SIZE, distro: str = DISTRO,
                 overwrite: bool = False):
        directory = os.path.normpath(directory)
        self.directory = directory
        self.name = os.path.basename(directory)
        self.file_name = f"{self.name}_0.mcap"
        self.path = os.path.join(directory, self.file_name)
        self.distro = distro
        if os.path.exists(os.path.join(directory, "metadata.yaml")) or os.path.exists(self.path):
            if not overwrite:
                raise BagError(f"{directory}: a bag exists there already")
            for f in (os.path.join(directory, "metadata.yaml"), self.path):
                if os.path.exists(f):
                    os.remove(f)
        os.makedirs(directory, exist_ok=True)
        self._file = _UnbufferedFile(self.path)
        # mcap.writer.Writer's file byte for byte (uncompressed chunks), ~8x faster a message
        self._writer = McapWriter(self._file, chunk_size)
        self._writer.start(profile=PROFILE, library=LIBRARY)
        self._schemas: dict[str, int] = {}
        self._topics: "OrderedDict[str, _Topic]" = OrderedDict()
        self.start_ns: int | None = None
        self.end_ns: int | None = None
        self.message_count = 0
        self.closed = False
        self._writer.add_metadata("rosbag2", {"serialized_metadata": _dump(self._information())})

    # -- topics and messages ------------------------------------------------
    def add_topic(self, topic: str, type_name: str, offered_qos: list | None = None,
                  type_description_hash: str | None = None) -> None:
        """Declare a topic (once; its schema is registered on first use of the type)."""
        if topic in self._topics:
            raise BagError(f"{topic}: topic added twice")
        pkg, sub, name = _split_type(type_name)
        type_name = f"{pkg}/{sub}/{name}"
        if type_name not in self._schemas:
            self._schemas[type_name] = self._writer.register_schema(
                name=type_name, encoding="ros2msg", data=message_definition(type_name).encode("utf-8"))
        qos = [OrderedDict(p) for p in (offered_qos or [])]
        h = type_hash(type_name) if type_description_hash is None else type_description_hash
        channel = self._writer.register_channel(
            topic=topic, message_encoding="cdr", schema_id=self._schemas[type_name],
            metadata={"offered_qos_profiles": qos_yaml(qos), "topic_type_hash": h})
        self._topics[topic] = _Topic(topic, type_name, qos, h, channel)

    def has_topic(self, topic: str) -> bool:
        return topic in self._topics

    def write(self, topic: str, data: bytes, log_time: int, publish_time: int | None = None) -> None:
        t = self._topics.get(topic)
        if t is None:
            raise BagError(f"{topic}: write before add_topic")
        log_time = int(log_time)
        self._writer.add_message(t.channel, log_time, data if type(data) is bytes else bytes(data),
                                 int(log_time if publish_time is None else publish_time), 0)
        t.count += 1
        self.message_count += 1
        if self.start_ns is None:
            self.start_ns = self.end_ns = log_time
        elif log_time < self.start_ns:
            self.start_ns = log_time
        elif log_time > self.end_ns:
            self.end_ns = log_time

    def channel_id(self, topic: str) -> int:
        """The MCAP channel of an added topic (for write_records)."""
        t = self._topics.get(topic)
        if t is None:
            raise BagError(f"{topic}: write before add_topic")
        return t.channel

    def write_records(self, items) -> None:
        """write() for each (channel id, log_time, data, publish_time) of ``items``, in one loop
        (offline tools writing a whole bag: ~1 us a message); ids from channel_id()."""
        w = self._writer
        before = dict(w._counts)
        had = w._message_count
        w.add_messages(items)
        if w._message_count == had:
            return
        for t in self._topics.values():
            t.count += w._counts.get(t.channel, 0) - before.get(t.channel, 0)
        self.message_count += w._message_count - had
        self.start_ns = w._start if self.start_ns is None else min(self.start_ns, w._start)
        self.end_ns = w._end if self.end_ns is None else max(self.end_ns, w._end)

    def counts(self) -> dict:
        return {name: t.count for name, t in self._topics.items()}

    # -- closing ----------------------------------------------------------------
    def _information(self, custom_data: dict | None = None) -> dict:
        start = self.start_ns or 0
        duration = (self.end_ns - self.start_ns) if self.start_ns is not None else 0
        return information(
            [(t.name, t.type, t.qos, t.hash, t.count) for t in self._topics.values()],
            start, duration, self.message_count, self.file_name, self.distro, custom_data)

    def close(self, custom_data: dict | None = None) -> None:
        """Finish the MCAP file (summary, indexes, final rosbag2 metadata record) and write
        metadata.yaml; ``custom_data`` (str -> str, rosbag2's map) goes into both. Idempotent."""
        if self.closed:
            return
        self.closed = True
        info = self._information(custom_data)
        self._writer.add_metadata("rosbag2", {"serialized_metadata": _dump(info)})
        self._writer.finish()
        self._file.close()
        write_metadata_yaml(self.directory, info)

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def information(topics, start_ns: int, duration_ns: int, message_count: int, file_name,
                distro: str = DISTRO, custom_data: dict | None = None, files: list | None = None) -> dict:
    """The ``rosbag2_bagfile_information`` mapping (version 9). ``topics``: (name, type,
    qos list, hash, count) tuples; ``file_name`` the bag's one file, or ``files`` its files as
    (name, start ns, duration ns, message count); ``custom_data`` str -> str (None: none)."""
    if files is None:
        files = [(file_name, start_ns, duration_ns, message_count)]
    custom = OrderedDict((str(k), str(v)) for k, v in custom_data.items()) if custom_data else None
    return OrderedDict([
        ("version", 9),
        ("storage_identifier", "mcap"),
        ("duration", {"nanoseconds": int(duration_ns)}),
        ("starting_time", {"nanoseconds_since_epoch": int(start_ns)}),
        ("message_count", int(message_count)),
        ("topics_with_message_count", [
            OrderedDict([
                ("topic_metadata", OrderedDict([
                    ("name", name), ("type", type_name), ("serialization_format", "cdr"),
                    ("offered_qos_profiles", [OrderedDict(p) for p in qos]),
                    ("type_description_hash", h),
                ])),
                ("message_count", int(count)),
            ]) for name, type_name, qos, h, count in topics]),
        ("compression_format", ""),
        ("compression_mode", ""),
        ("relative_file_paths", [f[0] for f in files]),
        ("files", [OrderedDict([
            ("path", name),
            ("starting_time", {"nanoseconds_since_epoch": int(f_start)}),
            ("duration", {"nanoseconds": int(f_duration)}),
            ("message_count", int(f_count)),
        ]) for name, f_start, f_duration, f_count in files]),
        ("custom_data", custom),
        ("ros_distro", distro),
    ])


# ---------------------------------------------------------------- reading (offline tools)
_RECORD_HEAD = struct.Struct("<BQ")
_MESSAGE_HEAD = struct.Struct("<HIQQ")
_MESSAGE_OP = 0x05


def chunk_messages(f, summary, channel_ids=None):
    """(channel id, log_time, publish_time, data bytes) of the messages in the chunks of an
    indexed MCAP file ``f`` (seekable, its ``summary`` read), in file order: each chunk read
    and decompressed by mcap (any compression it reads), then walked record by record here
    (~1 us a message, against ~30 us through mcap's record objects). ``channel_ids``: only
    those channels' messages, and a chunk whose message index lists none of them is skipped
    (one without message indexes is read)."""
    from mcap.data_stream import ReadDataStream
    from mcap.records import Chunk
    from mcap.stream_reader import get_chunk_data_stream
    for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        if (channel_ids is not None and ci.message_index_offsets
                and not any(cid in channel_ids for cid in ci.message_index_offsets)):
            continue
        f.seek(ci.chunk_start_offset + 1 + 8)            # past the chunk's opcode and length
        stream, size = get_chunk_data_stream(Chunk.read(ReadDataStream(f)))
        buf = stream.read(size)
        p = 0
        while p < size:
            op, length = _RECORD_HEAD.unpack_from(buf, p)
            if op == _MESSAGE_OP:
                cid, _seq, log_time, publish_time = _MESSAGE_HEAD.unpack_from(buf, p + 9)
                if channel_ids is None or cid in channel_ids:
                    yield cid, log_time, publish_time, buf[p + 31:p + 9 + length]
            p += 9 + length


def read_raw(path: str) -> tuple[dict, list]:
    """Every message of one finished MCAP file, undecoded: ({channel id: (topic, schema name,
    channel metadata)}, [(channel id, log_time, publish_time, data bytes)] in file order).
    The chunks are walked by :func:`chunk_messages`; a file without chunks goes through
    mcap's reader. BagError for a file without summary (a killed recorder's: ``reindex_bag``
    first)."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader
    with open(path, "rb") as f:
        try:
            summary = make_reader(f).get_summary()
        except (McapError, EOFError, OSError, struct.error) as exc:
            raise BagError(f"{path}: not a readable MCAP file ({exc})") from None
        if summary is None:
            raise BagError(f"{path}: no summary (the recorder died?): run reindex_bag on its folder first")
        channels = {cid: (ch.topic, summary.schemas[ch.schema_id].name if ch.schema_id in summary.schemas else "",
                          dict(ch.metadata)) for cid, ch in summary.channels.items()}
        if not summary.chunk_indexes:
            f.seek(0)
            return channels, [(ch.id, m.log_time, m.publish_time, bytes(m.data))
                              for _schema, ch, m in make_reader(f).iter_messages(log_time_order=False)]
        return channels, list(chunk_messages(f, summary))


def bag_files(directory: str) -> list:
    """The MCAP files of the bag ``directory``, in order: metadata.yaml's relative_file_paths,
    else (no metadata.yaml, e.g. a recorder killed before it wrote one, or none listed) the
    directory's .mcap files by name. FileNotFoundError naming the directory when it has neither."""
    meta = os.path.join(directory, "metadata.yaml")
    if os.path.isfile(meta):
        with open(meta, encoding="utf-8") as f:
            info = (safe_load(f) or {}).get("rosbag2_bagfile_information") or {}
        files = [os.path.join(directory, p) for p in info.get("relative_file_paths") or []]
        if files:
            return files
    files = sorted(f for f in os.listdir(directory) if f.endswith(".mcap")) if os.path.isdir(directory) else []
    if not files:
        raise FileNotFoundError(f"{directory}: not a bag (no metadata.yaml and no .mcap file)")
    return [os.path.join(directory, f) for f in files]


def copy_bag(source: str, dest: str, exclude=()) -> dict:
    """A copy of the bag directory ``source`` (its MCAP files merged into one, every message
    as it is, and its inputs/ and launch.yaml) without the topics in ``exclude``: e.g. a
    simulator's bag without /sim/ground_truth, as a real drive stack records it. Returns the
    messages per topic written."""
    import shutil
    with BagWriter(dest) as out:
        for path in bag_files(source):
            channels, messages = read_raw(path)
            for cid, lt, pt, data in messages:
                topic, type_name, m = channels[cid]
                if topic in exclude:
                    continue
                if not out.has_topic(topic):
                    qos = safe_load(m.get("offered_qos_profiles", "")) or []
                    out.add_topic(topic, type_name, qos, m.get("topic_type_hash"))
                out.write(topic, data, log_time=lt, publish_time=pt)
    for extra in ("inputs", "launch.yaml"):
        src = os.path.join(source, extra)
        if os.path.isdir(src):
            shutil.copytree(src, os.path.join(dest, extra), dirs_exist_ok=True)
        elif os.path.isfile(src):
            shutil.copy2(src, os.path.join(dest, extra))
    return out.counts()


def write_metadata_yaml(directory: str, info: dict) -> str:
    path = os.path.join(directory, "metadata.yaml")
    tmp = path + ".tmp"
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(_dump({"rosbag2_bagfile_information": info}))
    os.replace(tmp, path)
    return path


def reindex(directory: str) -> dict:
    """Make a bag whose recorder died usable again: :func:`umm_bringup.reindex.reindex`."""
    from .reindex import reindex as _reindex
    return _reindex(directory)


def main(argv=None) -> int:
    """``python -m umm_bringup.bag reindex DIR``: the same as ``reindex_bag DIR``."""
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2 or argv[0] != "reindex":
        print("usage: python -m umm_bringup.bag reindex BAG_DIR   (or: reindex_bag BAG_DIR)", file=sys.stderr)
        return 2
    from .reindex import main as _main
    return _main(argv[1:])


if __name__ == "__main__":
    sys.exit(main())
