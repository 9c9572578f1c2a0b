"""umm_common.messages: the per-state builders against rclpy's own constructors and its CDR round trip."""
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from umm_common import messages

NAMES = ["joint1", "joint2", "joint3"]


def reference_joint_state(stamp_ns, position, velocity, effort, frame_id=""):
    msg = JointState()
    msg.header.stamp.sec = stamp_ns // 1_000_000_000
    msg.header.stamp.nanosec = stamp_ns % 1_000_000_000
    msg.header.frame_id = frame_id
    msg.name = list(NAMES)
    for field, v in (("position", position), ("velocity", velocity), ("effort", effort)):
        if v is not None:
            setattr(msg, field, [float(x) for x in v])
    return msg


@pytest.mark.parametrize("fields", [(0, 1, 2), (2,), (0, 1), ()])
def test_joint_state_builder_equals_the_constructor_through_cdr(fields):
    stamp = 1_797_716_579_638_123_456
    rng = np.random.default_rng(3)
    values = [rng.normal(size=3) if k in fields else None for k in range(3)]
    fast = messages.arrays_to_joint_state(stamp, NAMES, *values, frame_id="base")
    ref = reference_joint_state(stamp, *values, frame_id="base")
    assert fast == ref
    # the same CDR but for the padding bytes, which rclpy's serializer leaves unset (umm_bringup.cdr)
    assert len(serialize_message(fast)) == len(serialize_message(ref))
    back = deserialize_message(serialize_message(fast), JointState)
    assert back == ref and list(back.name) == NAMES
    # and it reads back through the node-side conversion, checks included
    got = [f for k, f in enumerate(("position", "velocity", "effort")) if k in fields]
    stamp_back, arrays = messages.joint_state_to_arrays(fast, NAMES, got)
    assert stamp_back == stamp
    for k, f in enumerate(("position", "velocity", "effort")):
        if k in fields:
            np.testing.assert_array_equal(arrays[f], values[k])


def test_float_array_builder_equals_the_constructor_through_cdr():
    v = np.array([1.5, -2.25, 1e-300, 7.0])
    fast = messages.float_array(v, "u 123")
    ref = Float64MultiArray()
    ref.layout.dim = [MultiArrayDimension(label="u 123", size=4, stride=4)]
    ref.data = v.tolist()
    assert fast == ref
    assert len(serialize_message(fast)) == len(serialize_message(ref))
    assert deserialize_message(serialize_message(fast), Float64MultiArray) == ref
    assert messages.answered_stamp(fast) == 123
    np.testing.assert_array_equal(messages.float_array_to_vector(fast, 4), v)


def test_the_fast_path_is_the_one_in_use():
    """The generated classes of this ROS 2 have the layout the builders fill (else the
    constructors are used, and the tests above test those)."""
    assert messages._FAST
