"""umm_bringup.mcap_writer writes mcap's own Writer's file byte for byte (the reference:
mcap.writer.Writer, uncompressed chunks), and umm_bringup.cdr's JointState codec is
rosbags' serializer byte for byte."""
import io

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from mcap.writer import CompressionType, Writer
from rosbags.typesys import Stores, get_typestore

from umm_bringup.cdr import CdrError, JointStateEncoder, decode_joint_state
from umm_bringup.mcap_writer import McapWriter

TS = get_typestore(Stores.ROS2_JAZZY)


def write(make, messages, chunk_size, bulk=False):
    s = io.BytesIO()
    w = make(s, chunk_size)
    w.start(profile="ros2", library="test")
    w.add_metadata("rosbag2", {"serialized_metadata": ""})
    sid = w.register_schema(name="a/msg/A", encoding="ros2msg", data=b"float64 x")
    channels = {}
    for topic in sorted({m[0] for m in messages}) if bulk else []:
        channels[topic] = w.register_channel(topic=topic, message_encoding="cdr", schema_id=sid,
                                             metadata={"offered_qos_profiles": "[]", "k": topic})
    if bulk:
        items = ((channels[topic], log_time, data, log_time + 1) for topic, log_time, data in messages)
        if hasattr(w, "add_messages"):
            w.add_messages(items)
        else:
            for c, log_time, data, publish_time in items:
                w.add_message(channel_id=c, log_time=log_time, data=data, publish_time=publish_time, sequence=0)
    for topic, log_time, data in [] if bulk else messages:
        if topic not in channels:
            if topic == "/late":
                w.register_schema(name="b/msg/B", encoding="ros2msg", data=b"int8 y")
            channels[topic] = w.register_channel(topic=topic, message_encoding="cdr", schema_id=sid,
                                                 metadata={"offered_qos_profiles": "[]", "k": topic})
        w.add_message(channel_id=channels[topic], log_time=log_time, data=data, publish_time=log_time + 1, sequence=0)
    w.add_metadata("rosbag2", {"serialized_metadata": "final"})
    w.finish()
    return s.getvalue()


@settings(max_examples=40, deadline=None, derandomize=True)
@given(st.lists(st.tuples(st.sampled_from(["/a", "/b", "/late"]), st.integers(0, 10**12),
                          st.binary(min_size=0, max_size=300)), max_size=200),
       st.sampled_from([64, 1000, 768 * 1024]))
def test_the_file_is_mcaps_writers_byte_for_byte(messages, chunk_size):
    reference = write(lambda s, c: Writer(s, chunk_size=c, compression=CompressionType.NONE), messages, chunk_size)
    assert write(McapWriter, messages, chunk_size) == reference
    # add_messages in one call: the file of add_message one by one (channels registered first)
    one_by_one = write(lambda s, c: Writer(s, chunk_size=c, compression=CompressionType.NONE), messages, chunk_size,
                       bulk=True)
    assert write(McapWriter, messages, chunk_size, bulk=True) == one_by_one


def joint_state(stamp, names, p, v, e, frame="base"):
    T = TS.types
    time = T["builtin_interfaces/msg/Time"](sec=stamp // 10**9, nanosec=stamp % 10**9)
    return T["sensor_msgs/msg/JointState"](
        header=T["std_msgs/msg/Header"](stamp=time, frame_id=frame),
        name=names, position=np.array(p, float), velocity=np.array(v, float), effort=np.array(e, float))


@settings(max_examples=60, deadline=None, derandomize=True)
@given(st.integers(0, 2**31 * 10**9 - 1), st.lists(st.text("abcxyz_12", min_size=1, max_size=7), max_size=4),
       st.text("abc", max_size=5), st.data())
def test_joint_state_codec_is_rosbags_serializer(stamp, names, frame, data):
    n = len(names)
    vals = [data.draw(st.sampled_from([0, n])) for _ in range(3)]
    arrays = [data.draw(st.lists(st.floats(allow_nan=False), min_size=k, max_size=k)) for k in vals]
    reference = bytes(TS.serialize_cdr(joint_state(stamp, names, *arrays, frame=frame), "sensor_msgs/msg/JointState"))
    assert JointStateEncoder(names, frame).encode(stamp, *arrays) == reference
    s, got_names, *got = decode_joint_state(reference)
    assert s == stamp and got_names == names
    for a, b in zip(got, arrays):
        np.testing.assert_array_equal(a, np.array(b, float))


def test_not_a_joint_state_is_a_cdr_error():
    with pytest.raises(CdrError):
        decode_joint_state(b"\x00\x01\x00\x00\x01")
    with pytest.raises(CdrError):
        decode_joint_state(b"\x00\x00\x00\x00" + bytes(40))


def test_the_remembering_decoder_reads_what_the_plain_one_reads():
    from umm_bringup.cdr import JointStateDecoder
    dec = JointStateDecoder()
    msgs = [JointStateEncoder(names).encode(k * 1000 + 7, *arrays) for k, (names, arrays) in enumerate([
        (["a", "b"], ([1.0, 2.0], [], [3.0, 4.0])), (["a", "b"], ([5.0, 6.0], [], [7.0, 8.0])),
        (["a", "b"], ([1.0, 2.0], [9.0, 9.5], [3.0, 4.0])), (["ab", "b"], ([1.0, 2.0], [], [3.0, 4.0])),
        (["ba", "b"], ([1.5, 2.5], [], [3.5, 4.5]))])]
    for m in msgs:
        want, got = decode_joint_state(m), dec.decode(m)
        assert want[0] == got[0] and want[1] == list(got[1])
        for a, b in zip(want[2:], got[2:]):
            np.testing.assert_array_equal(a, b)


def test_bag_write_records_is_write_one_by_one(tmp_path):
    from umm_bringup.bag import BagWriter
    msgs = [("/a" if k % 3 else "/b", 1000 * k, bytes([k % 256]) * (k % 50), 1000 * k + 1) for k in range(3000)]

    def bag(parent, bulk):
        d = tmp_path / parent / "run"
        with BagWriter(str(d), chunk_size=4096) as w:
            w.add_topic("/a", "std_msgs/msg/Float64MultiArray", [])
            w.add_topic("/b", "std_msgs/msg/Float64MultiArray", [])
            if bulk:
                w.write_records((w.channel_id(t), lt, data, pt) for t, lt, data, pt in msgs)
            else:
                for t, lt, data, pt in msgs:
                    w.write(t, data, lt, pt)
        return (d / "run_0.mcap").read_bytes(), (d / "metadata.yaml").read_text()

    assert bag("one", False) == bag("many", True)


def rosbags_float64_multi_array(dims, offset, values) -> bytes:
    """rosbags' CDR of a std_msgs/Float64MultiArray (the reference the codec is held to)."""
    T = TS.types
    msg = T["std_msgs/msg/Float64MultiArray"](
        layout=T["std_msgs/msg/MultiArrayLayout"](
            dim=[T["std_msgs/msg/MultiArrayDimension"](label=lab, size=a, stride=b) for lab, a, b in dims],
            data_offset=offset), data=np.array(values, float))
    return bytes(TS.serialize_cdr(msg, "std_msgs/msg/Float64MultiArray"))


@settings(max_examples=60, deadline=None, derandomize=True)
@given(st.lists(st.tuples(st.text("abc u0123456789,", max_size=9), st.integers(0, 2**32 - 1),
                          st.integers(0, 2**32 - 1)), max_size=3),
       st.integers(0, 2**32 - 1), st.lists(st.floats(allow_nan=False), max_size=50))
def test_float64_multi_array_encoder_is_rosbags_serializer(dims, offset, values):
    """The composed recorder's encoder of rclpy Float64MultiArray objects (commands, ground
    truth): rosbags' CDR byte for byte, and rclpy reads it back as the same message."""
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    from umm_bringup.cdr import encode_float64_multi_array_msg, serialize
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=lab, size=a, stride=b) for lab, a, b in dims]
    msg.layout.data_offset = offset
    msg.data = values
    reference = rosbags_float64_multi_array(dims, offset, values)
    assert encode_float64_multi_array_msg(msg) == reference == serialize(msg)
    assert deserialize_message(reference, Float64MultiArray) == msg


@settings(max_examples=60, deadline=None, derandomize=True)
@given(st.lists(st.tuples(st.text("abc u0123456789,\u00e9", max_size=9), st.integers(0, 2**32 - 1),
                          st.integers(0, 2**32 - 1)), max_size=3),
       st.integers(0, 2**32 - 1), st.lists(st.floats(allow_nan=False), max_size=50))
def test_float64_multi_array_decoder_reads_rosbags_serializer(dims, offset, values):
    """The report's decoder of Float64MultiArray bytes (ground truth, commands) reads rosbags'
    CDR as the labels and values put in; truncated bytes are a CdrError."""
    from umm_bringup.cdr import decode_float64_multi_array
    data = rosbags_float64_multi_array(dims, offset, values)
    labels, got = decode_float64_multi_array(data)
    assert labels == [lab for lab, _, _ in dims]
    assert got.tolist() == [float(v) for v in values]
    if values:
        with pytest.raises(CdrError):
            decode_float64_multi_array(data[:-1])


@settings(max_examples=40, deadline=None, derandomize=True)
@given(st.integers(0, 2**31 * 10**9 - 1), st.lists(st.text("abcxyz_12", min_size=1, max_size=7), max_size=4),
       st.text("abc", max_size=5), st.data())
def test_joint_state_message_encoder_is_rosbags_serializer(stamp, names, frame, data):
    """serialize() of rclpy JointState objects: rosbags' CDR byte for byte; another type goes
    through rclpy's serialize_message."""
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    from umm_bringup.cdr import serialize
    from umm_common.messages import arrays_to_joint_state
    n = len(names)
    vals = [data.draw(st.sampled_from([0, n])) for _ in range(3)]
    arrays = [data.draw(st.lists(st.floats(allow_nan=False), min_size=k, max_size=k)) for k in vals]
    msg = arrays_to_joint_state(stamp, names, *[a if a else None for a in arrays], frame_id=frame)
    reference = bytes(TS.serialize_cdr(joint_state(stamp, names, *arrays, frame=frame), "sensor_msgs/msg/JointState"))
    assert serialize(msg) == reference
    s = String(data="hello")
    assert serialize(s) == serialize_message(s)
