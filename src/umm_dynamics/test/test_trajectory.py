"""JointReference sampling against its documented rules, on a reference known in closed form."""
import numpy as np
import pytest

from umm_dynamics.trajectory import JointReference


def ramp():
    t = np.linspace(0.0, 1.0, 11)
    q = np.column_stack([t ** 2, -t])            # q'' = 2 and 0: linear interpolation of q'' is exact
    qd = np.column_stack([2 * t, -np.ones_like(t)])
    qdd = np.column_stack([np.full_like(t, 2.0), np.zeros_like(t)])
    return JointReference(["a", "b"], t, q, qd, qdd)


def test_between_samples_linear_before_held_after_zero_velocity():
    ref = ramp()
    q, qd, qdd = ref.sample(0.25)                 # between 0.2 and 0.3: the chords of the samples
    np.testing.assert_allclose(q, [0.5 * (0.04 + 0.09), -0.25], rtol=0, atol=1e-15)
    np.testing.assert_allclose(qd, [0.5, -1.0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(qdd, [2.0, 0.0], rtol=0, atol=0)
    q0, qd0, _ = ref.sample(-1.0)                 # before the start: the first point
    np.testing.assert_array_equal(q0, [0.0, 0.0])
    np.testing.assert_array_equal(qd0, [0.0, -1.0])
    q1, qd1, qdd1 = ref.sample(1.0)               # at the last sample: its values
    np.testing.assert_array_equal(qd1, [2.0, -1.0])
    q2, qd2, qdd2 = ref.sample(2.0)               # after it: held, at rest
    np.testing.assert_array_equal(q2, q1)
    np.testing.assert_array_equal(qd2, [0.0, 0.0])
    np.testing.assert_array_equal(qdd2, [0.0, 0.0])
    np.testing.assert_allclose(ref.sample_jerk(0.5), [0.0, 0.0], atol=1e-12)   # q'' constant


@pytest.mark.parametrize("t", [float("nan"), float("inf"), -float("inf")])
def test_a_non_finite_time_is_refused(t):
    with pytest.raises(ValueError, match="finite"):
        ramp().sample(t)
    with pytest.raises(ValueError, match="finite"):
        ramp().sample_jerk(t)


def test_absolute_reference_is_immune_to_a_missed_first_state():
    """A reference stamped absolutely (reference_node start_time) through the message and back:
    a node whose first state is a later one samples it at the states' own times, i.e. as the
    relative reference is sampled from the true start; a relative reference anchored on that
    late first state is off by the states it missed."""
    from umm_common import messages
    from umm_dynamics.trajectory import AnchoredReference

    names = ["a", "b"]
    t = np.arange(0.0, 1.0 + 1e-9, 0.001)
    q = np.column_stack([np.sin(3 * t), t ** 2])
    qd = np.column_stack([3 * np.cos(3 * t), 2 * t])
    qdd = np.column_stack([-9 * np.sin(3 * t), 2 + 0 * t])
    rel = JointReference(names, t, q, qd, qdd)
    start = 1_800_000_000_250_000_000                      # ns of ROS time
    msg = messages.reference_to_msg(rel, start)
    absolute = AnchoredReference()
    absolute.set(JointReference(names, *messages.trajectory_to_arrays(msg, names)),
                 relative=messages.stamp_to_ns(msg.header.stamp) == 0)
    late = AnchoredReference()
    late.set(rel, relative=True)
    first = start + 5_000_000                              # the states 0-4 never seen
    for ref in (absolute, late):
        ref.anchor(first)
    for k in (5, 10, 400):
        stamp = start + k * 1_000_000
        # (absolute times are doubles of ~1.8e9 s: 0.24 us apart, ~1e-6 rad at these speeds)
        np.testing.assert_allclose(absolute.sample(stamp)[0], rel.sample(k * 1e-3)[0], atol=1e-5)
    assert abs(late.sample(start + 10_000_000)[0][0] - rel.sample(0.010)[0][0]) > 1e-3
