"""observer_node in-process: one disturbance per drive state, paired by stamp; P fallback."""
import time

import numpy as np
import pytest

import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from umm_common import diagnostics, messages  # noqa: E402
from umm_common.config import ConfigError  # noqa: E402
from umm_observer import observer_node  # noqa: E402
from umm_observer.observer_node import ObserverNode, validate_parameters  # noqa: E402

NAMES = ["joint1", "joint2", "joint3"]


@pytest.fixture
def rig():
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=32)
    node = ObserverNode(context=ctx, parameter_overrides=[Parameter("pairing_timeout", value=0.2),
                                                      Parameter("use_drive_states", value=True)])
    helper = rclpy.create_node("observer_test_helper", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    ex.add_node(helper)
    got = []
    helper.create_subscription(JointState, "/observer/disturbance", got.append, 10)
    ds = helper.create_publisher(JointState, "/drive_states", 10)
    pt = helper.create_publisher(JointState, "/idp/torques", 10)
    yield node, ex, got, ds, pt
    rclpy.shutdown(context=ctx)


def spin_until(ex, cond, limit=10.0):
    end = time.monotonic() + limit
    while time.monotonic() < end and not cond():
        ex.spin_once(timeout_sec=0.02)
    return cond()


def test_lockstep_pairing_and_fallback(rig):
    node, ex, got, ds, pt = rig
    a = np.array([100.0, -50.0, 10.0])
    for k in range(3):
        stamp = k * 1_000_000
        ds.publish(messages.arrays_to_joint_state(stamp, NAMES, np.zeros(3), a, np.full(3, 0.01)))
        spin_until(ex, lambda: False, 0.05)
        assert len(got) == k                      # waits for the P of this stamp
        pt.publish(messages.arrays_to_joint_state(stamp, NAMES, effort=np.ones(3)))
        assert spin_until(ex, lambda: len(got) == k + 1)
        assert messages.stamp_to_ns(got[-1].header.stamp) == stamp
        assert np.all(np.isfinite(got[-1].effort))
    assert node.p_fallbacks == 0
    # a state whose P never comes: published after the wall timeout with the latest P, WARN
    ds.publish(messages.arrays_to_joint_state(3_000_000, NAMES, np.zeros(3), a, np.full(3, 0.01)))
    assert spin_until(ex, lambda: len(got) == 4)
    assert node.p_fallbacks == 1
    assert node.statuses()[-1].level == diagnostics.WARN


def test_validate_parameters():
    with pytest.raises(ConfigError, match="variant: must be one of"):
        validate_parameters({"variant": "magic"})
    with pytest.raises(ConfigError, match="g_star: must be > 0"):
        validate_parameters({"g_star": 0.0})


def test_duplicate_or_stale_state_is_dropped_not_a_reset(rig):
    """Issue 12 item 4: a duplicate or a 100 ms old /drive_states is dropped and counted; the
    observers and the detector keep their state (before: D^ back to 0, alarms cleared) and no
    spike of D^ comes out of it."""
    node, ex, got, ds, pt = rig
    a = np.array([100.0, -50.0, 10.0])
    for k in range(200):
        stamp = k * 1_000_000
        ds.publish(messages.arrays_to_joint_state(stamp, NAMES, np.zeros(3), a, np.full(3, 0.01)))
        pt.publish(messages.arrays_to_joint_state(stamp, NAMES, effort=np.ones(3)))
        assert spin_until(ex, lambda: len(got) == k + 1)
    before = np.array(got[-1].effort)
    assert np.any(np.abs(before) > 0)
    for stale in (199_000_000, 99_000_000):                     # duplicate, then 100 ms old
        ds.publish(messages.arrays_to_joint_state(stale, NAMES, np.zeros(3), 2 * a, np.full(3, 0.02)))
        spin_until(ex, lambda: False, 0.2)
    assert node.dropped == 2 and len(got) == 200 and node.new_runs == 0
    np.testing.assert_array_equal(node.drives.ip * node.observer.estimate, before)
    ds.publish(messages.arrays_to_joint_state(200_000_000, NAMES, np.zeros(3), a, np.full(3, 0.01)))
    pt.publish(messages.arrays_to_joint_state(200_000_000, NAMES, effort=np.ones(3)))
    assert spin_until(ex, lambda: len(got) == 201)
    np.testing.assert_allclose(got[-1].effort, before, rtol=0.05, atol=0.05)   # continues, no spike


def test_drive_commands_taken_and_bad_ones_counted(rig):
    """observer_node subscribes /drive_commands (use_drive_commands, default on): a labelled
    command answering state k is the one held before state k + 1 (used, counted); a bad one
    (wrong length, non-finite) is rejected and counted, never a crash, and that state falls back
    to the measured current (counted missing); states go on being estimated."""
    from std_msgs.msg import Float64MultiArray
    node, ex, got, ds, pt = rig
    assert node.use_commands
    cmd = node.create_publisher(Float64MultiArray, "/drive_commands", 10)
    a = np.array([100.0, -50.0, 10.0])
    bad = {2: [0.1, 0.2], 4: [0.1, float("nan"), 0.3]}
    for k in range(8):
        stamp = k * 1_000_000
        ds.publish(messages.arrays_to_joint_state(stamp, NAMES, np.zeros(3), a, np.full(3, 0.01)))
        pt.publish(messages.arrays_to_joint_state(stamp, NAMES, effort=np.ones(3)))
        assert spin_until(ex, lambda: len(got) == k + 1)
        cmd.publish(messages.float_array(bad.get(k, [0.5, -0.2, 0.1]), messages.command_label(stamp)))
        assert spin_until(ex, lambda: node.commands.received == k + 1)
    c = node.commands.counters()
    assert c["commands_rejected"] == 2 and c["commands_received"] == 8
    assert c["commands_used"] == 5 and c["commands_missing"] == 2     # states 1..7: 3 and 5 without
    assert all(np.all(np.isfinite(m.effort)) for m in got)
    status = node.statuses()[-1]
    assert status.level == diagnostics.WARN and "2 drive commands rejected" in status.message


def test_validate_command_interface(tmp_path):
    with pytest.raises(ConfigError, match="command_interface: must be one of"):
        validate_parameters({"command_interface": "torque"})
    f = tmp_path / "drives.yaml"
    f.write_text("defaults: {J: 1.0e-4, R: 0.2, L: 0.002, kg: 35.0, ip: 100.0, kw: 0.02, km: 0.02, kv: 0.005, "
                 "Mfr: 0.06, u_max: 10.0, i_max: 200.0}\njoints: {joint1: {}}\n")
    with pytest.raises(ConfigError, match="command_interface.*current_bandwidth"):
        validate_parameters({"drives": str(f), "command_interface": "current"})
    validate_parameters({"drives": str(f), "command_interface": "current", "use_drive_commands": False})


def test_command_transport_is_validated_naming_file_and_field(tmp_path):
    """command_transport (s, >= 0) through the one validation path: a bad value in a parameter
    file is a ConfigError naming that file and the field."""
    import yaml
    from umm_common.config import ros_parameters
    data = yaml.safe_load(open("config/nodes/observer_node.yaml"))
    assert data["observer_node"]["ros__parameters"]["command_transport"] == 0.0     # listed, default 0
    assert validate_parameters(ros_parameters("config/nodes/observer_node.yaml", "observer_node"))[
        "command_transport"] == 0.0
    for bad in (-1e-4, "soon"):
        data["observer_node"]["ros__parameters"]["command_transport"] = bad
        path = tmp_path / "observer_node.yaml"
        path.write_text(yaml.safe_dump(data))
        with pytest.raises(ConfigError) as exc:
            validate_parameters(ros_parameters(str(path), "observer_node"))
        assert str(path) in str(exc.value) and "command_transport" in exc.value.field


def test_realtime_switch_is_the_commands_arrival_delay(monkeypatch):
    """timing realtime: each state's drive command is the answer to the previous state, the one
    before it is held until it arrived, and the switch is its receipt time minus the answered
    stamp plus command_transport, clamped to [0, dt] (the receipt clock faked: the states'
    stamps are the wall clock in real time)."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=33)
    try:
        node = ObserverNode(context=ctx, parameter_overrides=[
            Parameter("use_drive_states", value=True), Parameter("timing", value="realtime"),
            Parameter("input_wait", value=0.0), Parameter("command_transport", value=1e-4)])
        assert node.active and node.realtime       # autostart
        seen = []
        step = node.core.step

        def recording(stamp, *args):
            seen.append((stamp, args[4], args[5], args[6]))
            return step(stamp, *args)
        node.core.step = recording
        a = np.array([100.0, -50.0, 10.0])
        ms = 1_000_000
        delays = [300_000, 450_000, 2_000_000, 500_000]      # the third is later than a period: clamped
        for k in range(5):
            node._on_torques(messages.arrays_to_joint_state(k * ms, NAMES, effort=np.ones(3)))
            node._on_drive_state(messages.arrays_to_joint_state(k * ms, NAMES, np.zeros(3), a, np.full(3, 0.01)))
            if k < len(delays):
                monkeypatch.setattr(observer_node, "now_ns", lambda node, k=k: k * ms + delays[k])
                node._on_command(messages.float_array(np.full(3, float(k)), messages.command_label(k * ms)))
        assert [s[0] for s in seen] == [k * ms for k in range(5)]
        assert seen[0][1] is None and seen[1][2] is None                    # nothing held before
        for k in (2, 3, 4):
            stamp, cmd, before, switch = seen[k]
            assert np.all(cmd == k - 1) and np.all(before == k - 2)
            assert switch == pytest.approx(min(delays[k - 1] * 1e-9 + 1e-4, 1e-3))
        assert node.commands.used == 4
    finally:
        rclpy.shutdown(context=ctx)
