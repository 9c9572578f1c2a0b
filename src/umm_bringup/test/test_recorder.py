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
from rclpy.duration import Duration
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

ROOT = Path(__file__).resolve().parents[3]
N = 1500


def publishers(node):
    return {
        "/clock": node.create_publisher(Clock, "/clock",
                                        QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)),
        # a writer history of every sample: a datagram the loaded machine drops is repaired from it
        # (depth 10 lost 47 of 1500 on a loaded CI run: overwritten before the repair)
        "/joint_states": node.create_publisher(JointState, "/joint_states", N),
        "/sim/ground_truth": node.create_publisher(Float64MultiArray, "/sim/ground_truth", N),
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
        latched = src.create_publisher(RosPath, "/reference_path",
                                       QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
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
        # every topic whose publisher is in the graph goes into the bag before its first message
        # (its message definition read from disk then, not on the first message's path)
        while time.monotonic() < t_end and not all(rec.bag.has_topic(t) for t in pubs):
            ex.spin_once(timeout_sec=0.05)
        assert all(rec.bag.has_topic(t) for t in pubs) and not rec.counts().get("/joint_states")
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
    assert ((bag_dir / "inputs" / "paper_circle.yaml").read_text()
            == (ROOT / "config/scenarios/paper_circle.yaml").read_text())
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
        stamps = [m.publish_time
                  for _s, _ch, m in make_reader(f).iter_messages(topics=["/joint_states"], log_time_order=False)]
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
            # ~1 kHz of steps (3 topics), well within what the recorder is measured to take with nothing lost
            # (docs/recording.md, ~10k messages/s) with room for a loaded machine; at 0.2 ms a
            # step (~10k/s) this test lost 60 of 1500 on a loaded run, a throughput limit, not the
            # drain on SIGINT/SIGTERM it checks
            time.sleep(0.001)
        for topic in ("/joint_states", "/sim/ground_truth"):   # the recorder has every sample before the signal
            assert pubs[topic].wait_for_all_acked(Duration(seconds=20)), topic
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
    assert counts["/joint_states"] == N and counts["/sim/ground_truth"] == N
    # /clock is best effort (as rosgraph publishes it): on a loaded machine a few may be dropped
    # by the middleware; the reliable topics above are complete
    assert 0.9 * N <= counts["/clock"] <= N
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
    # ~3 x 6000 messages of 60-120 bytes fill several 64 KiB chunks; the unfinished one is lost
    assert info["message_count"] > 3000
    assert counts["/joint_states"] <= 6000
    with AnyReader([bag_dir]) as r:
        assert r.message_count == info["message_count"]
        ks = [int(r.deserialize(raw, c.msgtype).position[0]) for c, t, raw in r.messages()
              if c.topic == "/joint_states"]
    # in order, each once (a recorder starved of CPU may have lost some: counted, not reordered)
    assert ks and ks == sorted(set(ks)) and ks[0] >= 1


# ------------------------------------------------------------------ parameters of a recorder started by hand
def _recorder_by_hand(tmp_path, *args, params_file=None):
    path = ros2run.executable_path("umm_bringup", "recorder_node")
    pf = str(params_file or ROOT / "config/nodes/recorder_node.yaml")
    env = dict(os.environ, ROS_DOMAIN_ID="45")
    return subprocess.run([path, "--ros-args", "--params-file", pf, *args], env=env, capture_output=True,
                          text=True, timeout=60, cwd=tmp_path), pf


def _with_key(tmp_path, key, value):
    data = yaml.safe_load((ROOT / "config/nodes/recorder_node.yaml").read_text())
    data["recorder_node"]["ros__parameters"][key] = value
    p = tmp_path / "recorder_node.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


@pytest.mark.parametrize("case", ["wrong_type", "bag_under_a_file", "bag_not_creatable", "unknown_key",
                                  "empty_file", "empty_topics"])
def test_recorder_by_hand_parameter_errors_are_one_line_and_exit_2(tmp_path, case):
    """Each was a traceback (wrong type, unwritable bag) or silently accepted (unknown key, an
    empty file or topics list: nothing recorded), and errors named the node, not the file."""
    bag = tmp_path / "b"
    args, pf, field = ["-p", f"bag:={bag}"], None, None
    if case == "wrong_type":
        args += ["-p", "queue_depth:=abc"]
        field, text = "queue_depth", "must be an integer, got 'abc'"
    elif case == "bag_under_a_file":
        (tmp_path / "afile").write_text("x")
        bag = tmp_path / "afile" / "b"
        args = ["-p", f"bag:={bag}"]
        field, text = "bag", "is not a directory"
    elif case == "bag_not_creatable":
        bag = Path("/proc/umm_no_such_dir/b")
        args = ["-p", f"bag:={bag}"]
        field, text = "bag", str(bag.parent.parent)
    elif case == "unknown_key":
        pf = _with_key(tmp_path, "queue_dept", 5)
        field, text = "queue_dept", "unknown key"
    elif case == "empty_file":
        pf = tmp_path / "empty.yaml"
        pf.write_text("")
        field, text = "topics", "is empty and record_all is false"
    else:
        pf = _with_key(tmp_path, "topics", [""])
        field, text = "topics", "nothing would be recorded"
    r, pf = _recorder_by_hand(tmp_path, *args, params_file=pf)
    assert r.returncode == 2, r.stdout + r.stderr
    assert "Traceback" not in r.stderr + r.stdout
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith("[ERROR]")]
    assert len(errors) == 1, r.stderr
    assert errors[0].startswith(f"[ERROR] {pf}") and f"recorder_node.ros__parameters.{field}: " in errors[0], errors[0]
    assert text in errors[0], errors[0]
    assert not bag.exists()


def test_recorder_table_defaults():
    from umm_bringup.recorder_node import PARAMETERS, validate_parameters
    from umm_common.config import ConfigError
    assert PARAMETERS.defaults()["queue_depth"] == 10000
    p = validate_parameters({"topics": ["/x:std_msgs/msg/String"]})
    assert p["queue_depth"] == 10000 and p["step_period"] == 0.0
    with pytest.raises(ConfigError, match="record_all"):
        validate_parameters({})
    assert validate_parameters({"record_all": True})["topics"] == []


# ------------------------------------------------------------------ lost messages: counted and reported
def test_stamp_gaps_and_lost_events_are_counted_and_reported(tmp_path, capsys):
    """Gaps in the stamps of per-step topics and rmw message-lost events are counted per topic,
    on /diagnostics (WARN), in metadata.yaml custom_data and in the line printed at the end;
    the recorder's idle/busy status is published at once on every change."""
    from diagnostic_msgs.msg import DiagnosticArray
    from types import SimpleNamespace

    ctx = Context()
    rclpy.init(context=ctx, domain_id=45)
    bag_dir = tmp_path / "gaps"
    statuses = []
    holes = {k for k in range(1, 301) if k % 50 == 7}         # 6 states never published
    try:
        src = rclpy.create_node("test_source", context=ctx)
        pubs = publishers(src)
        src.create_subscription(DiagnosticArray, "/diagnostics",
                                lambda m: statuses.extend((time.monotonic(), s) for s in m.status
                                                          if s.name == "recorder_node: recording"), 50)
        rec = RecorderNode(context=ctx, parameter_overrides=[
            Parameter("use_sim_time", value=True), Parameter("bag", value=str(bag_dir)),
            Parameter("topics", value=["/clock:rosgraph_msgs/msg/Clock", "/joint_states:sensor_msgs/msg/JointState",
                                       "/sim/ground_truth:std_msgs/msg/Float64MultiArray"]),
            Parameter("step_period", value=0.001), Parameter("idle_time", value=0.2),
        ])
        assert rec._subs["/joint_states"].qos_profile.depth == 10000
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(src)
        ex.add_node(rec)
        t_end = time.monotonic() + 20
        while time.monotonic() < t_end and not all(pb.get_subscription_count() >= 1 for pb in pubs.values()):
            ex.spin_once(timeout_sec=0.05)
        for k in range(1, 301):
            if k not in holes:
                publish_step(pubs, k)
            ex.spin_once(timeout_sec=0)
            ex.spin_once(timeout_sec=0)
        t_sent = time.monotonic()
        drain(ex, rec, idle=0.3)
        t_end = time.monotonic() + 5
        while time.monotonic() < t_end and not any(s.values and dict((kv.key, kv.value) for kv in s.values)
                                                   .get("idle") == "true" and t > t_sent for t, s in statuses):
            ex.spin_once(timeout_sec=0.05)
        rec._on_lost("/clock", SimpleNamespace(total_count_change=9))     # what rmw reports for a lossy link
        rec.report()
        for _ in range(40):
            ex.spin_once(timeout_sec=0.02)
        assert rec.lost.gaps == {"/joint_states": 6}      # /clock is no step topic (sim_node clock_period)
        assert rec.lost.by_topic() == {"/clock": 9, "/joint_states": 6}     # the larger count of each topic
        n_before = len(statuses)
        publish_step(pubs, 301)                                            # busy again: said at once
        for _ in range(20):
            ex.spin_once(timeout_sec=0.02)
        rec.finish()
        ex.shutdown()
    finally:
        rclpy.shutdown(context=ctx)
    vals = [(t, s.level, {kv.key: kv.value for kv in s.values}) for t, s in statuses]
    idle_after = [v for t, _lvl, v in vals if t > t_sent and v["idle"] == "true"]
    assert idle_after, "no idle status after the messages"
    last = [(lvl, v) for _t, lvl, v in vals[:n_before]][-1]
    assert last[0] == bytes([1]) and last[1]["lost"] == "15" and last[1]["lost /clock"] == "9"
    assert any(v["idle"] == "false" for _t, _l, v in vals[n_before:])
    info = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    custom = info["custom_data"]
    assert custom["umm.lost_messages"] == "15"
    assert yaml.safe_load(custom["umm.lost_by_topic"]) == {"/clock": 9, "/joint_states": 6}
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]}
    assert counts["/joint_states"] == 301 - len(holes) and counts["/sim/ground_truth"] == 301 - len(holes)
    out = capsys.readouterr().out
    assert "recorder_node: WARNING: 15 messages lost: /clock 9" in out
    with AnyReader([bag_dir]) as r:
        assert r.message_count == info["message_count"]


def test_a_burst_is_recorded_or_counted_as_lost(tmp_path):
    """10 000 messages at full speed (~50k/s) from a depth-100 publisher: every message is in
    the bag or counted as lost (rmw message-lost events, stamp gaps), the loss is in
    metadata.yaml and in the last line of the recorder's output, exit 0."""
    n = 10000
    bag_dir = tmp_path / "burst"
    path = ros2run.executable_path("umm_bringup", "recorder_node")
    env = dict(os.environ, ROS_DOMAIN_ID="47")
    proc = subprocess.Popen([path, "--ros-args", "--params-file", str(ROOT / "config/nodes/recorder_node.yaml"),
                             "-p", f"bag:={bag_dir}", "-p", "step_period:=0.001"], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        ctx = Context()
        rclpy.init(context=ctx, domain_id=47)
        try:
            node = rclpy.create_node("test_burst", context=ctx)
            pub = node.create_publisher(JointState, "/joint_states", 100)
            t_end = time.monotonic() + 60
            while time.monotonic() < t_end and pub.get_subscription_count() < 1:
                assert proc.poll() is None, proc.stdout.read().decode()
                time.sleep(0.05)
            time.sleep(0.5)
            js = JointState(name=["a", "b", "c"], position=[0.0, 0.0, 0.0])
            t0 = time.monotonic()
            for k in range(1, n + 1):
                js.header.stamp.sec, js.header.stamp.nanosec = stamp(k)
                js.position[0] = float(k)
                pub.publish(js)
            rate = n / (time.monotonic() - t0)
            pub.wait_for_all_acked(Duration(seconds=30))   # as a node that ends does (sim_node)
            time.sleep(0.5)
        finally:
            rclpy.shutdown(context=ctx)
        proc.send_signal(signal.SIGINT)
        out = proc.communicate(timeout=60)[0].decode()
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, out
    info = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]}
    lost = yaml.safe_load(info["custom_data"]["umm.lost_by_topic"])
    written, missing = counts["/joint_states"], lost.get("/joint_states", 0)
    assert written + missing == n, (written, missing, rate, info["custom_data"])
    last = [ln for ln in out.splitlines() if ln.startswith("recorder_node: ")][-1]
    assert ("nothing lost" in last) if not missing else (f"{missing} messages lost: /joint_states {missing}" in last)
    with AnyReader([bag_dir]) as r:
        ks = [int(r.deserialize(raw, c.msgtype).position[0])
              for c, _t, raw in r.messages() if c.topic == "/joint_states"]
    assert ks == sorted(ks) and len(ks) == written
