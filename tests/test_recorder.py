"""recorder_node with small test publishers: every message published is in the bag (counts from
the publishers' side), QoS and type hashes as the graph reports them, sim-time log times,
inputs copied; SIGTERM finishes the bag of a recorder process, SIGKILL leaves it recoverable."""
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
import rclpy
import yaml
from mcap.reader import make_reader
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosbags.highlevel import AnyReader
from rosgraph_msgs.msg import Clock
from nav_msgs.msg import Path as RosPath
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from umm_bringup import bag as bagmod
from umm_bringup import ros2run
from umm_bringup.recorder_node import RecorderNode, drain

ROOT = Path(__file__).resolve().parents[1]
N = 1500


def publishers(node):
    return {
        "/clock": node.create_publisher(Clock, "/clock", QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)),
        "/joint_states": node.create_publisher(JointState, "/joint_states", 10),
        "/sim/ground_truth": node.create_publisher(Float64MultiArray, "/sim/ground_truth", 10),
    }


def stamp(k):
    return k // 1000, (k % 1000) * 1_000_000


def publish_step(pubs, k):
    sec, nsec = stamp(k)
    c = Clock()
    c.clock.sec, c.clock.nanosec = sec, nsec
    pubs["/clock"].publish(c)
    js = JointState(name=["a", "b", "c"], position=[float(k), 0.0, 0.0])
    js.header.stamp.sec, js.header.stamp.nanosec = sec, nsec
    pubs["/joint_states"].publish(js)
    pubs["/sim/ground_truth"].publish(Float64MultiArray(data=[float(k)] * 4))


def test_in_process_recorder_counts_qos_hashes_and_sim_time(tmp_path):
    ctx = Context()
    rclpy.init(context=ctx, domain_id=45)
    bag_dir = tmp_path / "rec_a"
    try:
        src = rclpy.create_node("test_source", context=ctx)
        latched = src.create_publisher(RosPath, "/reference_path", QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        p = RosPath()
        p.header.frame_id = "base_link"
        latched.publish(p)                      # before the recorder exists: transient local delivers it
        pubs = publishers(src)
        rec = RecorderNode(context=ctx, parameter_overrides=[
            Parameter("use_sim_time", value=True),
            Parameter("bag", value=str(bag_dir)),
            Parameter("topics", value=["/clock:rosgraph_msgs/msg/Clock", "/joint_states:sensor_msgs/msg/JointState",
                                       "/reference_path:nav_msgs/msg/Path", "/sim/ground_truth"]),
            Parameter("copy_files", value=[str(ROOT / "config/scenarios/paper_circle.yaml")]),
        ])
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(src)
        ex.add_node(rec)
        t_end = time.monotonic() + 20
        # wait until the recorder matched every publisher (the typed-later topic included)
        while time.monotonic() < t_end and not (
                all(pb.get_subscription_count() >= 1 for pb in pubs.values()) and rec.counts().get("/reference_path")):
            ex.spin_once(timeout_sec=0.05)
        for k in range(1, N + 1):
            publish_step(pubs, k)
            ex.spin_once(timeout_sec=0)
            ex.spin_once(timeout_sec=0)
        drain(ex, rec, idle=0.5)
        graph_hash = {t: str(src.get_publishers_info_by_topic(t)[0].topic_type_hash)
                      for t in ("/clock", "/joint_states", "/reference_path", "/sim/ground_truth")}
        rec.finish()
        ex.shutdown()
    finally:
        rclpy.shutdown(context=ctx)
    info = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    # the clock is best effort: on one host nothing is dropped at this rate, and the count must say so
    assert {k: v["message_count"] for k, v in topics.items()} == {
        "/reference_path": 1, "/clock": N, "/joint_states": N, "/sim/ground_truth": N}
    for t, h in graph_hash.items():
        assert topics[t]["topic_metadata"]["type_description_hash"] == h
    assert topics["/reference_path"]["topic_metadata"]["offered_qos_profiles"][0]["durability"] == "transient_local"
    assert topics["/clock"]["topic_metadata"]["offered_qos_profiles"][0]["reliability"] == "best_effort"
    assert topics["/sim/ground_truth"]["topic_metadata"]["type"] == "std_msgs/msg/Float64MultiArray"
    assert (bag_dir / "inputs" / "paper_circle.yaml").read_text() == (ROOT / "config/scenarios/paper_circle.yaml").read_text()
    # log times are sim time (the /clock the recorder had seen), publish times the message stamps
    with AnyReader([bag_dir]) as r:
        conns = [c for c in r.connections if c.topic == "/joint_states"]
        got = [(t, int(r.deserialize(raw, c.msgtype).position[0])) for c, t, raw in r.messages(connections=conns)]
    # in order, receive times on the sim clock (between the first and the last /clock published)
    assert [k for _t, k in got] == list(range(1, N + 1))
    times = [t for t, _k in got]
    assert times == sorted(times) and 0 <= times[0] and times[-1] <= N * 1_000_000
    assert times[-1] >= N * 1_000_000 // 2
    with open(bag_dir / "rec_a_0.mcap", "rb") as f:
        stamps = [m.publish_time for _s, _ch, m in make_reader(f).iter_messages(topics=["/joint_states"], log_time_order=False)]
    assert stamps == [k * 1_000_000 for k in range(1, N + 1)]   # publish_time = the header stamp


def _recorder_process(bag_dir, domain):
    path = ros2run.executable_path("umm_bringup", "recorder_node")
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    return subprocess.Popen([path, "--ros-args", "--params-file", str(ROOT / "config/nodes/recorder_node.yaml"),
                             "-p", f"bag:={bag_dir}"], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            start_new_session=True)


def _publish_to(proc, domain, n):
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    try:
        node = rclpy.create_node("test_source", context=ctx)
        pubs = publishers(node)
        t_end = time.monotonic() + 60
        while time.monotonic() < t_end and not all(p.get_subscription_count() >= 1 for p in pubs.values()):
            assert proc.poll() is None, proc.stdout.read().decode()
            time.sleep(0.05)
        time.sleep(0.3)
        for k in range(1, n + 1):
            publish_step(pubs, k)
            time.sleep(0.0002)
        time.sleep(0.5)
    finally:
        rclpy.shutdown(context=ctx)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_recorder_process_finishes_the_bag_on_sigint_and_sigterm(tmp_path, sig):
    assert os.environ.get("AMENT_PREFIX_PATH"), "run the tests through ./test.sh (colcon install sourced)"
    bag_dir = tmp_path / "rec_p"
    proc = _recorder_process(bag_dir, 46)
    try:
        _publish_to(proc, 46, N)
        proc.send_signal(sig)
        out = proc.communicate(timeout=30)[0].decode()
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, out
    info = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]}
    assert counts["/joint_states"] == N and counts["/sim/ground_truth"] == N and counts["/clock"] == N
    with AnyReader([bag_dir]) as r:
        assert r.message_count == info["message_count"]


def test_recorder_process_killed_leaves_a_recoverable_bag(tmp_path):
    assert os.environ.get("AMENT_PREFIX_PATH"), "run the tests through ./test.sh (colcon install sourced)"
    bag_dir = tmp_path / "rec_k"
    proc = _recorder_process(bag_dir, 47)
    try:
        _publish_to(proc, 47, 6000)
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert not (bag_dir / "metadata.yaml").exists()
    info = bagmod.reindex(str(bag_dir))
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]}
    # ~3 x 6000 messages of 60-120 bytes fill at least one 768 KiB chunk; the unfinished one is lost
    assert info["message_count"] > 3000
    assert counts["/joint_states"] <= 6000
    with AnyReader([bag_dir]) as r:
        assert r.message_count == info["message_count"]
        ks = [int(r.deserialize(raw, c.msgtype).position[0]) for c, t, raw in r.messages()
              if c.topic == "/joint_states"]
    assert ks == list(range(1, len(ks) + 1))
