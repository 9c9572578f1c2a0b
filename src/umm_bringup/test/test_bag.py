"""The bag writer (umm_bringup.bag) against independent readers: mcap, mcap_ros2, rosbags.
Messages are serialised by rosbags (not by the code under test) and decoded by the others."""
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import NonSeekingReader, make_reader
from mcap.exceptions import EndOfFile
from mcap_ros2.reader import read_ros2_messages
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from umm_bringup import bag as bagmod
from umm_bringup.bag import BagWriter, qos_profile

TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types["builtin_interfaces/msg/Time"]
H = TS.types["std_msgs/msg/Header"]


def joint_state(k):
    JS = TS.types["sensor_msgs/msg/JointState"]
    m = JS(header=H(stamp=T(sec=k // 1000, nanosec=(k % 1000) * 1_000_000), frame_id=""),
           name=["j1", "j2", "j3"], position=np.array([k, 2.0, 3.0]), velocity=np.array([0.1, 0.2, 0.3]),
           effort=np.array([], dtype=float))
    return TS.serialize_cdr(m, "sensor_msgs/msg/JointState")


def path_msg(n):
    P = TS.types["nav_msgs/msg/Path"]
    PS = TS.types["geometry_msgs/msg/PoseStamped"]
    Pose = TS.types["geometry_msgs/msg/Pose"]
    Pt = TS.types["geometry_msgs/msg/Point"]
    Q = TS.types["geometry_msgs/msg/Quaternion"]
    poses = [PS(header=H(stamp=T(sec=0, nanosec=k), frame_id="base"),
                pose=Pose(position=Pt(x=float(k), y=0.5, z=0.01), orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0)))
             for k in range(n)]
    return TS.serialize_cdr(P(header=H(stamp=T(sec=0, nanosec=0), frame_id="base"), poses=poses), "nav_msgs/msg/Path")


def clock(k):
    C = TS.types["rosgraph_msgs/msg/Clock"]
    return TS.serialize_cdr(C(clock=T(sec=k // 1000, nanosec=(k % 1000) * 1_000_000)), "rosgraph_msgs/msg/Clock")


LATCHED = qos_profile(depth=1, durability="transient_local")
BEST_EFFORT = qos_profile(depth=1, reliability="best_effort")
N = 6000


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    d = tmp_path_factory.mktemp("bags") / "run_a"
    with BagWriter(str(d)) as b:
        b.add_topic("/reference_path", "nav_msgs/msg/Path", [LATCHED])
        b.add_topic("/joint_states", "sensor_msgs/msg/JointState", [qos_profile(), qos_profile(depth=5)])
        b.add_topic("/clock", "rosgraph_msgs/msg/Clock", [BEST_EFFORT])
        b.add_topic("/silent", "std_msgs/msg/Float64MultiArray", [])
        b.write("/reference_path", path_msg(50), log_time=0, publish_time=0)
        for k in range(1, N + 1):
            b.write("/clock", clock(k), log_time=k * 1_000_000)
            b.write("/joint_states", joint_state(k), log_time=k * 1_000_000 + 10, publish_time=k * 1_000_000)
    return d


def test_layout_and_metadata_yaml(recorded):
    assert sorted(os.listdir(recorded)) == ["metadata.yaml", "run_a_0.mcap"]
    info = yaml.safe_load((recorded / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    # every key the Jazzy reader requires, version 9
    assert set(info) == {"version", "storage_identifier", "duration", "starting_time", "message_count",
                         "topics_with_message_count", "compression_format", "compression_mode",
                         "relative_file_paths", "files", "custom_data", "ros_distro"}
    assert info["version"] == 9 and info["storage_identifier"] == "mcap" and info["ros_distro"] == "jazzy"
    assert info["relative_file_paths"] == ["run_a_0.mcap"]
    assert info["message_count"] == 1 + 2 * N
    assert info["starting_time"]["nanoseconds_since_epoch"] == 0
    assert info["duration"]["nanoseconds"] == N * 1_000_000 + 10
    f = info["files"][0]
    assert f["path"] == "run_a_0.mcap" and f["message_count"] == 1 + 2 * N
    assert f["duration"] == info["duration"] and f["starting_time"] == info["starting_time"]
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    assert {k: v["message_count"] for k, v in topics.items()} == {
        "/reference_path": 1, "/joint_states": N, "/clock": N, "/silent": 0}
    js = topics["/joint_states"]["topic_metadata"]
    assert js["type"] == "sensor_msgs/msg/JointState" and js["serialization_format"] == "cdr"
    assert isinstance(js["offered_qos_profiles"], list) and len(js["offered_qos_profiles"]) == 2
    assert list(js["offered_qos_profiles"][0]) == [
        "history", "depth", "reliability", "durability", "deadline", "lifespan", "liveliness",
        "liveliness_lease_duration", "avoid_ros_namespace_conventions"]
    assert js["offered_qos_profiles"][0]["deadline"] == {"sec": 9223372036, "nsec": 854775807}


def test_mcap_records_match_metadata(recorded):
    info = yaml.safe_load((recorded / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    with open(recorded / "run_a_0.mcap", "rb") as f:
        r = make_reader(f)
        assert r.get_header().profile == "ros2"
        s = r.get_summary()
        assert s.statistics.message_count == info["message_count"]
        assert s.statistics.message_start_time == info["starting_time"]["nanoseconds_since_epoch"]
        assert s.statistics.message_end_time - s.statistics.message_start_time == info["duration"]["nanoseconds"]
        by_topic = {c.topic: c for c in s.channels.values()}
        meta = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
        for topic, ch in by_topic.items():
            assert ch.message_encoding == "cdr"
            assert set(ch.metadata) == {"offered_qos_profiles", "topic_type_hash"}
            assert (yaml.safe_load(ch.metadata["offered_qos_profiles"])
                    == meta[topic]["topic_metadata"]["offered_qos_profiles"])
            assert ch.metadata["topic_type_hash"] == meta[topic]["topic_metadata"]["type_description_hash"]
            assert s.statistics.channel_message_counts.get(ch.id, 0) == meta[topic]["message_count"]
            sch = s.schemas[ch.schema_id]
            assert sch.encoding == "ros2msg" and sch.name == meta[topic]["topic_metadata"]["type"]
        # chunked, uncompressed, about CHUNK_SIZE (64 KiB) each
        size = bagmod.CHUNK_SIZE
        assert len(s.chunk_indexes) >= 2
        assert all(ci.compression == "" for ci in s.chunk_indexes)
        assert all(ci.uncompressed_size <= size + 4096 for ci in s.chunk_indexes)
        assert max(ci.uncompressed_size for ci in s.chunk_indexes) > 0.9 * size
        # the rosbag2 metadata record, at open and at close; the last one is metadata.yaml's content
        recs = [m for m in r.iter_metadata() if m.name == "rosbag2"]
        assert len(recs) == 2 and all(set(m.metadata) == {"serialized_metadata"} for m in recs)
        assert yaml.safe_load(recs[-1].metadata["serialized_metadata"]) == info
        assert yaml.safe_load(recs[0].metadata["serialized_metadata"])["message_count"] == 0


def test_type_hashes_are_the_rosidl_ones(recorded):
    # the RIHS01 hash the message package itself carries (independent of the writer's JSON lookup)
    from nav_msgs.msg import Path as RosPath
    from sensor_msgs.msg import JointState
    with open(recorded / "run_a_0.mcap", "rb") as f:
        chans = {c.topic: c for c in make_reader(f).get_summary().channels.values()}
    for topic, cls in (("/joint_states", JointState), ("/reference_path", RosPath)):
        expected = _rosidl_hash(cls)
        assert chans[topic].metadata["topic_type_hash"] == expected


def _rosidl_hash(cls):
    """The hash rclpy reports for a publisher of this type (graph information)."""
    import rclpy
    from rclpy.context import Context
    ctx = Context()
    rclpy.init(context=ctx, domain_id=44)
    try:
        node = rclpy.create_node("hash_probe", context=ctx, start_parameter_services=False)
        node.create_publisher(cls, "/hash_probe", 1)
        info = node.get_publishers_info_by_topic("/hash_probe")[0]
        return str(info.topic_type_hash)
    finally:
        rclpy.shutdown(context=ctx)


def test_schema_texts_carry_every_dependency(recorded):
    with open(recorded / "run_a_0.mcap", "rb") as f:
        s = make_reader(f).get_summary()
    text = {sc.name: sc.data.decode() for sc in s.schemas.values()}
    path = text["nav_msgs/msg/Path"]
    blocks = path.split("\n" + "=" * 80 + "\n")
    assert blocks[0] == open(bagmod._interface_file("nav_msgs/msg/Path", ".msg")).read()
    names = [b.splitlines()[0] for b in blocks[1:]]
    assert sorted(names) == sorted({"MSG: geometry_msgs/PoseStamped", "MSG: geometry_msgs/Pose",
                                    "MSG: geometry_msgs/Point", "MSG: geometry_msgs/Quaternion",
                                    "MSG: std_msgs/Header", "MSG: builtin_interfaces/Time"})
    assert len(names) == len(set(names))
    # depth first, sorted: PoseStamped's subtree comes before std_msgs/Header
    assert names.index("MSG: geometry_msgs/Point") < names.index("MSG: std_msgs/Header")


def test_mcap_ros2_decodes_every_message(recorded):
    counts, last = {}, {}
    for m in read_ros2_messages(str(recorded / "run_a_0.mcap")):
        counts[m.channel.topic] = counts.get(m.channel.topic, 0) + 1
        last[m.channel.topic] = m
    assert counts == {"/reference_path": 1, "/clock": N, "/joint_states": N}
    js = last["/joint_states"].ros_msg
    assert list(js.position) == [N, 2.0, 3.0] and list(js.name) == ["j1", "j2", "j3"]
    assert last["/joint_states"].log_time_ns == N * 1_000_000 + 10
    assert last["/joint_states"].publish_time_ns == N * 1_000_000
    assert len(last["/reference_path"].ros_msg.poses) == 50
    assert last["/reference_path"].ros_msg.poses[49].pose.position.x == 49.0


def test_rosbags_opens_the_directory(recorded):
    with AnyReader([Path(recorded)]) as r:
        assert r.message_count == 1 + 2 * N
        conns = {c.topic: c for c in r.connections}
        assert conns["/joint_states"].msgcount == N and conns["/silent"].msgcount == 0
        qos = conns["/reference_path"].ext.offered_qos_profiles[0]
        assert qos.durability.name == "TRANSIENT_LOCAL" and qos.depth == 1
        assert conns["/clock"].ext.offered_qos_profiles[0].reliability.name == "BEST_EFFORT"
        n = 0
        for c, t, raw in r.messages(connections=[conns["/joint_states"]]):
            n += 1
            msg = r.deserialize(raw, c.msgtype)
            assert msg.position[0] == n and t == n * 1_000_000 + 10
        assert n == N


def test_killed_writer_leaves_the_complete_chunks_readable(tmp_path):
    """SIGKILL in the middle of a recording: every message of each chunk written so far can be
    read back in order; reindex makes the directory a complete bag again."""
    d = tmp_path / "killed"
    script = textwrap.dedent(f"""
        import os, signal, sys
        sys.path[:0] = {sys.path!r}
        from test_bag import joint_state
        from umm_bringup.bag import BagWriter, qos_profile
        b = BagWriter({str(d)!r})
        b.add_topic("/joint_states", "sensor_msgs/msg/JointState", [qos_profile()])
        for k in range(1, 20001):
            b.write("/joint_states", joint_state(k), log_time=k)
        os.kill(os.getpid(), signal.SIGKILL)
    """)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([os.path.dirname(__file__)] + sys.path))
    p = subprocess.run([sys.executable, "-c", script], env=env, cwd=os.path.dirname(__file__), timeout=120)
    assert p.returncode == -signal.SIGKILL
    assert not (d / "metadata.yaml").exists()
    got = []
    with open(d / "killed_0.mcap", "rb") as f:
        try:
            for _schema, _channel, msg in NonSeekingReader(f).iter_messages(log_time_order=False):
                got.append(msg.log_time)
        except EndOfFile:
            pass
    # 20000 messages of ~116 bytes: at least two full 768 KiB chunks reached the disk; what was
    # in the unfinished chunk is lost, nothing else
    assert len(got) >= 10000 and len(got) < 20000
    assert got == list(range(1, len(got) + 1))
    info = bagmod.reindex(str(d))
    assert info["message_count"] == len(got)
    with AnyReader([Path(d)]) as r:
        assert r.message_count == len(got)
        last = None
        for c, t, raw in r.messages():
            last = r.deserialize(raw, c.msgtype)
        assert last.position[0] == len(got)
    assert sum(1 for _ in read_ros2_messages(str(d / "killed_0.mcap"))) == len(got)


def test_unknown_type_is_a_clear_error(tmp_path):
    with BagWriter(str(tmp_path / "x")) as b:
        with pytest.raises(bagmod.BagError, match="no_such_msgs"):
            b.add_topic("/x", "no_such_msgs/msg/Thing")
        with pytest.raises(bagmod.BagError, match="before add_topic"):
            b.write("/y", b"", 0)
    with pytest.raises(bagmod.BagError, match="exists"):
        BagWriter(str(tmp_path / "x"))


def test_custom_data_goes_into_metadata_yaml_and_the_final_record(tmp_path):
    """The recorder's loss counts: rosbag2's custom_data (string -> string) in metadata.yaml and
    in the MCAP's final rosbag2 metadata record; every reader still opens the bag."""
    d = tmp_path / "custom"
    with BagWriter(str(d)) as b:
        b.add_topic("/clock", "rosgraph_msgs/msg/Clock", [BEST_EFFORT])
        for k in range(1, 11):
            b.write("/clock", clock(k), log_time=k)
        b.close(custom_data={"umm.lost_messages": 4, "umm.lost_by_topic": '{"/clock": 4}'})
    info = yaml.safe_load((d / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["custom_data"] == {"umm.lost_messages": "4", "umm.lost_by_topic": '{"/clock": 4}'}
    with open(d / "custom_0.mcap", "rb") as f:
        records = [m for m in make_reader(f).iter_metadata() if m.name == "rosbag2"]
    final = yaml.safe_load(records[-1].metadata["serialized_metadata"])
    assert final["custom_data"]["umm.lost_messages"] == "4" and final["message_count"] == 10
    with AnyReader([Path(d)]) as r:
        assert r.message_count == 10


def test_report_reads_what_was_written_in_log_time_order(tmp_path):
    """The report's bag reader (umm_bringup.report.read_messages: the fast CDR decoders for
    JointState and Float64MultiArray, the generic one for the rest) gives back the values
    rosbags serialised, per topic in log-time order even where the file's order is not
    (a stepped clock), joint names in the order each message has them."""
    from umm_bringup.report import read_messages
    JS = TS.types["sensor_msgs/msg/JointState"]
    FA, L, D = (TS.types[f"std_msgs/msg/{n}"] for n in ("Float64MultiArray", "MultiArrayLayout", "MultiArrayDimension"))
    d = tmp_path / "b"
    with BagWriter(str(d)) as b:
        b.add_topic("/joint_states", "sensor_msgs/msg/JointState", [qos_profile()])
        b.add_topic("/truth", "std_msgs/msg/Float64MultiArray", [qos_profile()])
        b.add_topic("/clock", "rosgraph_msgs/msg/Clock", [BEST_EFFORT])
        log = [1, 2, 3, 5, 4, 6]                  # the fifth arrived "before" the fourth
        for k, lt in enumerate(log):
            names = ["j1", "j2"] if k % 2 else ["j2", "j1"]
            m = JS(header=H(stamp=T(sec=k, nanosec=7 * k), frame_id=""), name=names,
                   position=np.array([k, -k], float), velocity=np.array([], float), effort=np.array([0.5 * k, 1.0]))
            b.write("/joint_states", TS.serialize_cdr(m, "sensor_msgs/msg/JointState"), log_time=lt)
            fa = FA(layout=L(dim=[D(label="t,x", size=2, stride=2)], data_offset=0), data=np.array([k, 1.5 * k]))
            b.write("/truth", TS.serialize_cdr(fa, "std_msgs/msg/Float64MultiArray"), log_time=lt)
            b.write("/clock", clock(k), log_time=lt)
    rec, times = read_messages(str(d), ("/joint_states", "/truth", "/clock", "/absent"))
    order = [0, 1, 2, 4, 3, 5]
    assert times["/joint_states"].tolist() == [t * 1e-9 for t in sorted(log)]
    assert [m[0] for m in rec["/joint_states"]] == [k * 1_000_000_000 + 7 * k for k in order]
    assert [list(m[1]) for m in rec["/joint_states"]] == [["j1", "j2"] if k % 2 else ["j2", "j1"] for k in order]
    assert [m[2].tolist() for m in rec["/joint_states"]] == [[k, -k] for k in order]
    assert [m[3].size for m in rec["/joint_states"]] == [0] * 6
    assert [m[4].tolist() for m in rec["/joint_states"]] == [[0.5 * k, 1.0] for k in order]
    assert [(m[0], m[1].tolist()) for m in rec["/truth"]] == [(["t,x"], [k, 1.5 * k]) for k in order]
    assert [m.clock.nanosec // 1_000_000 for m in rec["/clock"]] == order     # the generic decoder
    assert rec["/absent"] == [] and times["/absent"].size == 0


@pytest.mark.parametrize("compression,index", [("ZSTD", "ALL"), ("LZ4", "ALL"), ("NONE", "CHUNK")])
def test_report_reads_split_compressed_and_unindexed_chunks(tmp_path, compression, index):
    """The report's reader on files written by mcap's own Writer: compressed chunks (zstd, lz4),
    chunks without message indexes (IndexType CHUNK: only the chunk index), small chunks, and a
    bag split over two files whose channel and schema ids differ (registered in another order):
    every message back, in order, file after file."""
    from mcap.writer import CompressionType, IndexType, Writer
    from umm_bringup.report import read_messages
    JS = TS.types["sensor_msgs/msg/JointState"]
    FA, L, D = (TS.types[f"std_msgs/msg/{n}"] for n in ("Float64MultiArray", "MultiArrayLayout", "MultiArrayDimension"))
    d = tmp_path / "split"
    d.mkdir()
    k = 0
    for part, order in enumerate((("/js", "/fa"), ("/fa", "/js"))):
        with open(d / f"split_{part}.mcap", "wb") as fh:
            w = Writer(fh, chunk_size=2048, compression=getattr(CompressionType, compression),
                       index_types=getattr(IndexType, index))
            w.start("ros2", "test")
            ids = {}
            for topic in order:
                name = "sensor_msgs/msg/JointState" if topic == "/js" else "std_msgs/msg/Float64MultiArray"
                sid = w.register_schema(name=name, encoding="ros2msg", data=b"")
                ids[topic] = w.register_channel(topic=topic, message_encoding="cdr", schema_id=sid)
            for _ in range(150):
                m = JS(header=H(stamp=T(sec=0, nanosec=k), frame_id=""), name=["a", "b"],
                       position=np.array([k, 0.5], float), velocity=np.array([], float), effort=np.array([], float))
                w.add_message(ids["/js"], log_time=k, data=bytes(TS.serialize_cdr(m, "sensor_msgs/msg/JointState")),
                              publish_time=k)
                fa = FA(layout=L(dim=[D(label="v", size=1, stride=1)], data_offset=0), data=np.array([2.0 * k]))
                fa_cdr = bytes(TS.serialize_cdr(fa, "std_msgs/msg/Float64MultiArray"))
                w.add_message(ids["/fa"], log_time=k, data=fa_cdr, publish_time=k)
                k += 1
            w.finish()
    rec, times = read_messages(str(d), ("/js", "/fa"))
    assert [m[0] for m in rec["/js"]] == list(range(300))
    assert [m[2].tolist() for m in rec["/js"]] == [[j, 0.5] for j in range(300)]
    assert [m[1].tolist() for m in rec["/fa"]] == [[2.0 * j] for j in range(300)]
    assert times["/fa"].tolist() == [j * 1e-9 for j in range(300)]
