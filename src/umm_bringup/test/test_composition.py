"""umm_bringup.composition against what a subscriber and the recorder receive: every per-step
message exactly once, by call, also after the publishing node was cleaned up and configured
again (its new publisher wired at once), nothing to a node that is not configured."""
import time

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from umm_bringup.composition import IntraProcess
from umm_bringup.recorder_node import RecorderNode
from umm_common import messages, topics
from umm_common.lifecycle import ManagedNode


class Publisher(ManagedNode):
    def __init__(self, **kwargs):
        super().__init__("fake_drives", **kwargs)

    def configure(self):
        self.pub = self.create_publisher(JointState, "/joint_states", topics.state_qos())


class Listener(ManagedNode):
    def __init__(self, **kwargs):
        super().__init__("listener", **kwargs)
        self.stamps = []

    def configure(self):
        self.create_subscription(JointState, "/joint_states", self.on_state, topics.state_qos())

    def on_state(self, msg):
        self.stamps.append(messages.stamp_to_ns(msg.header.stamp))


def test_reconfigured_nodes_are_wired_again_and_nothing_is_delivered_twice(tmp_path):
    ctx = Context()
    rclpy.init(context=ctx, domain_id=83)
    try:
        rec = RecorderNode(context=ctx, parameter_overrides=[
            Parameter("bag", value=str(tmp_path / "bag")),
            Parameter("topics", value=["/joint_states:sensor_msgs/msg/JointState"])])
        pub = Publisher(context=ctx)
        lis = Listener(context=ctx)
        ip = IntraProcess([rec, pub, lis], host=rec)
        assert ip.wire() == {"/joint_states": 2}
        ex = SingleThreadedExecutor(context=ctx)
        for n in (rec, pub, lis):
            ex.add_node(n)

        def spin(seconds):
            t_end = time.monotonic() + seconds
            while time.monotonic() < t_end:
                ex.spin_once(timeout_sec=0.02)

        def publish(ks):
            for k in ks:
                pub.pub.publish(messages.arrays_to_joint_state(k * 1_000_000, ["a"], [0.0], [0.0], [0.0]))
            spin(0.3)

        publish(range(5))
        assert lis.stamps == [k * 1_000_000 for k in range(5)] and rec.counts()["/joint_states"] == 5
        # the publisher's node cleaned up and configured again: a new publisher, wired by the hook
        pub.trigger_deactivate()
        pub.trigger_cleanup()
        pub.trigger_configure()
        pub.trigger_activate()
        # the listener too: its new subscription goes, its callback is still fed (once)
        lis.trigger_deactivate()
        lis.trigger_cleanup()
        publish(range(5, 8))                          # not configured: the listener gets nothing
        lis.trigger_configure()
        lis.trigger_activate()
        publish(range(8, 12))
        assert lis.stamps == [k * 1_000_000 for k in list(range(5)) + list(range(8, 12))]
        assert rec.counts()["/joint_states"] == 12    # every message recorded once, none through DDS too
        assert pub.pub.get_subscription_count() == 0  # no middleware subscriber left in the process
    finally:
        rec.finish()
        rclpy.try_shutdown(context=ctx)
