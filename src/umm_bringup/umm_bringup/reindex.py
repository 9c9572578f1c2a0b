"""reindex_bag: make a bag usable again after its recorder was killed (``kill -9``, a crash, a
full disk) or after its folder was renamed. docs/recording.md, "After a SIGKILL".

    reindex_bag BAG_DIR [BAG_DIR ...]
    python -m umm_bringup.reindex BAG_DIR

A killed recorder leaves ``<bag>/<name>_0.mcap`` without its summary and footer (only the
chunks written so far, the last one perhaps cut in the middle) and no ``metadata.yaml``, so
``ros2 bag``, rosbags' AnyReader and mcap's seeking reader cannot open the bag. For every
``*.mcap`` file of the folder (whatever its name: after a rename the files keep theirs) this
reads the file front to back as far as it is complete; a file without summary is rewritten as
a finished MCAP file (summary, indexes, footer) holding every message of its complete chunks, in
their order, with their schemas and channels; then ``metadata.yaml`` is rebuilt from what the
files hold, with the files' actual names. The recorder's ``custom_data`` (loss counts) is kept
when the file has the recorder's final metadata record. Like ``ros2 bag reindex``, plus the
recovery of unfinished files.
"""
from __future__ import annotations

import argparse
import os
import re
import struct
import sys
from collections import OrderedDict
from dataclasses import dataclass, field

import yaml

from umm_common.config import safe_load

from .bag import CHUNK_SIZE, LIBRARY, PROFILE, _dump, _UnbufferedFile, information, write_metadata_yaml


class ReindexError(RuntimeError):
    """The folder holds no bag that can be recovered."""


@dataclass
class FileContent:
    """What one MCAP file holds, read as a stream."""

    name: str
    complete: bool                       # had a readable summary: left as it is
    schemas: dict = field(default_factory=dict)
    channels: "OrderedDict" = field(default_factory=OrderedDict)
    counts: dict = field(default_factory=dict)          # channel id -> messages
    messages: list = field(default_factory=list)        # only when the file is rewritten
    start: int | None = None
    end: int | None = None
    total: int = 0
    bad_chunks: int = 0
    truncated: bool = False
    rosbag2: dict | None = None          # the last rosbag2 metadata record (serialized_metadata)


def mcap_files(directory: str) -> list[str]:
    """The folder's ``*.mcap`` files in rosbag2's order (``<name>_<index>.mcap`` by index)."""
    def key(name):
        m = re.search(r"_(\d+)\.mcap$", name)
        return (int(m.group(1)) if m else -1, name)
    return sorted((f for f in os.listdir(directory) if f.endswith(".mcap")
                   and os.path.isfile(os.path.join(directory, f))), key=key)


def _is_complete(path: str) -> bool:
    from mcap.exceptions import McapError
    from mcap.reader import make_reader
    try:
        with open(path, "rb") as f:
            return make_reader(f).get_summary() is not None
    except (McapError, EOFError, ValueError, OSError, struct.error, KeyError):
        return False


def read_file(path: str) -> FileContent:
    """Every record of ``path`` up to the first incomplete or corrupt one (chunks with a bad
    CRC are skipped)."""
    from mcap.exceptions import McapError
    from mcap.records import Channel, Chunk, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader, breakup_chunk

    errors = (McapError, EOFError, ValueError, OSError, struct.error, KeyError)
    content = FileContent(name=os.path.basename(path), complete=_is_complete(path))

    def take(rec):
        if isinstance(rec, Schema):
            content.schemas.setdefault(rec.id, rec)
        elif isinstance(rec, Channel):
            content.channels.setdefault(rec.id, rec)
        elif isinstance(rec, Message):
            content.counts[rec.channel_id] = content.counts.get(rec.channel_id, 0) + 1
            content.total += 1
            content.start = rec.log_time if content.start is None else min(content.start, rec.log_time)
            content.end = rec.log_time if content.end is None else max(content.end, rec.log_time)
            if not content.complete:
                content.messages.append(rec)
        elif isinstance(rec, Metadata) and rec.name == "rosbag2":
            try:
                content.rosbag2 = safe_load(rec.metadata.get("serialized_metadata", "")) or None
            except yaml.YAMLError:
                pass

    with open(path, "rb") as f:
        try:
            for rec in StreamReader(f, skip_magic=False, emit_chunks=True).records:
                if isinstance(rec, Chunk):
                    try:
                        inner = list(breakup_chunk(rec, validate_crc=True))
                    except errors:
                        content.bad_chunks += 1
                        continue
                    for r in inner:
                        take(r)
                else:
                    take(rec)
        except errors:
            content.truncated = True      # everything up to the last complete record counts
    return content


def rewrite(path: str, content: FileContent) -> None:
    """``path`` rewritten as a finished MCAP file with the recovered records (atomically)."""
    from mcap.writer import CompressionType, Writer

    tmp = path + ".recovered"
    out = _UnbufferedFile(tmp)
    try:
        w = Writer(out, chunk_size=CHUNK_SIZE, compression=CompressionType.NONE)
        w.start(profile=PROFILE, library=LIBRARY + " (recovered by reindex_bag)")
        schema_ids = {sid: w.register_schema(name=s.name, encoding=s.encoding, data=s.data)
                      for sid, s in content.schemas.items()}
        channel_ids = {cid: w.register_channel(topic=ch.topic, message_encoding=ch.message_encoding,
                                               schema_id=schema_ids.get(ch.schema_id, 0),
                                               metadata=dict(ch.metadata))
                       for cid, ch in content.channels.items()}
        for m in content.messages:
            if m.channel_id not in channel_ids:
                continue           # (its channel record was lost: cannot be written)
            w.add_message(channel_id=channel_ids[m.channel_id], log_time=m.log_time, data=m.data,
                          publish_time=m.publish_time, sequence=m.sequence)
        if content.rosbag2 is not None:
            w.add_metadata("rosbag2", {"serialized_metadata": _dump(content.rosbag2)})
        w.finish()
    finally:
        out.close()
    os.replace(tmp, path)


def reindex(directory: str) -> dict:
    """Recover and reindex the bag in ``directory`` (see the module's doc); returns the new
    ``rosbag2_bagfile_information``. ReindexError when there is nothing to recover."""
    directory = os.path.normpath(directory)
    if not os.path.isdir(directory):
        raise ReindexError(f"{directory}: not a directory")
    names = mcap_files(directory)
    if not names:
        raise ReindexError(f"{directory}: no .mcap file in it")
    contents = [read_file(os.path.join(directory, n)) for n in names]
    topics: "OrderedDict[str, list]" = OrderedDict()
    files, custom, notes = [], None, []
    start = end = None
    total = 0
    for c in contents:
        for cid, ch in c.channels.items():
            schema = c.schemas.get(ch.schema_id)
            if ch.topic not in topics:
                qos = safe_load(ch.metadata.get("offered_qos_profiles", "[]")) or []
                topics[ch.topic] = [ch.topic, schema.name if schema else "", qos,
                                    ch.metadata.get("topic_type_hash", ""), 0]
            topics[ch.topic][4] += c.counts.get(cid, 0)
        dropped = sum(n for cid, n in c.counts.items() if cid not in c.channels)
        f_start = c.start or 0
        files.append((c.name, f_start, (c.end - c.start) if c.start is not None else 0, c.total - dropped))
        total += c.total - dropped
        if c.start is not None:
            start = c.start if start is None else min(start, c.start)
            end = c.end if end is None else max(end, c.end)
        final = (c.rosbag2 or {}).get("custom_data")
        if final:
            custom = dict(final)
        if not c.complete:
            notes.append(f"{c.name}: recovered {c.total - dropped} messages"
                         + (f", {c.bad_chunks} corrupt chunks skipped" if c.bad_chunks else ""))
    custom = OrderedDict(custom or {})
    if notes:
        custom["umm.reindexed"] = ("; ".join(notes)
                                   + " (the recorder did not finish: messages after the last complete chunk are lost)")
    info = information([tuple(t) for t in topics.values()], start or 0, (end - start) if start is not None else 0,
                       total, None, files=files, custom_data=custom or None)
    for c in contents:
        if not c.complete:
            if c.rosbag2 is None or not c.rosbag2.get("message_count"):
                c.rosbag2 = OrderedDict(info)       # (the killed recorder's record is the empty one of the start)
            rewrite(os.path.join(directory, c.name), c)
    write_metadata_yaml(directory, info)
    return info


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="reindex_bag", description=__doc__.split("\n\n")[0])
    ap.add_argument("bags", nargs="+", metavar="BAG_DIR", help="bag folder(s) (holding the *.mcap files)")
    a = ap.parse_args(argv)
    rc = 0
    for d in a.bags:
        try:
            info = reindex(d)
        except (ReindexError, OSError) as exc:
            print(f"reindex_bag: {exc}", file=sys.stderr)
            rc = 1
            continue
        note = (info.get("custom_data") or {}).get("umm.reindexed")
        print(f"{d}: {info['message_count']} messages in {len(info['topics_with_message_count'])} topics, "
              f"files {', '.join(info['relative_file_paths'])}; metadata.yaml written"
              + (f" ({note})" if note else ""))
    return rc


if __name__ == "__main__":
    sys.exit(main())
