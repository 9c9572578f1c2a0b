"""controller_node in-process: one command per state, lockstep pairing, missing-input fallback."""
import itertools
import time

import numpy as np
import pytest

import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402

from umm_dynamics import load_drives
from umm_common import diagnostics, messages  # noqa: E402
from umm_dynamics.trajectory import JointReference  # noqa: E402
from umm_controller.control import ControllerParams, TACDController  # noqa: E402
from umm_controller.controller_node import ControllerNode, validate_parameters  # noqa: E402
from umm_common.topics import latched_qos  # noqa: E402
from umm_common.config import ConfigError  # noqa: E402

NAMES = ["joint1", "joint2", "joint3"]
DOMAIN = 31


_domains = itertools.cycle(range(DOMAIN, 40))


@pytest.fixture
def ctx():
    """A fresh context per test, each in its own domain: a latched reference published by one
    test must not reach the next one while DDS forgets the old participants."""
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=next(_domains))
    yield context
    rclpy.shutdown(context=context)


def make(ctx, **params):
    overrides = [Parameter(k, value=v) for k, v in params.items()]
    node = ControllerNode(context=ctx, parameter_overrides=overrides)
    helper = rclpy.create_node("controller_test_helper", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    ex.add_node(helper)
    got = []
    helper.create_subscription(Float64MultiArray, "/drive_commands", lambda m: got.append(list(m.data)), 10)
    pubs = {t: helper.create_publisher(JointState, t, 10)
            for t in ("/joint_states", "/drive_states", "/idp/torques", "/observer/disturbance")}
    pubs["ref"] = helper.create_publisher(JointTrajectory, "/reference_trajectory", latched_qos())
    return node, helper, ex, got, pubs


def spin_until(ex, cond, limit=10.0):
    end = time.monotonic() + limit
    while time.monotonic() < end and not cond():
        ex.spin_once(timeout_sec=0.02)
    return cond()


Q = np.array([0.3, -0.2, 0.5])
QD = np.array([0.1, 0.2, -0.1])
P = np.array([1.0, -2.0, 0.5])
REF = JointReference(NAMES, [0.0, 1.0], [Q + 0.01, Q + 0.02], [QD, QD], [np.zeros(3), np.zeros(3)])


def publish_state(pubs, stamp, with_P=True, with_D=True):
    pubs["/joint_states"].publish(messages.arrays_to_joint_state(stamp, NAMES, Q, QD, np.zeros(3)))
    pubs["/drive_states"].publish(messages.arrays_to_joint_state(stamp, NAMES, 100 * Q, 100 * QD, np.zeros(3)))
    if with_P:
        pubs["/idp/torques"].publish(messages.arrays_to_joint_state(stamp, NAMES, effort=P))
    if with_D:
        pubs["/observer/disturbance"].publish(messages.arrays_to_joint_state(stamp, NAMES, effort=np.full(3, 3.0)))


def expected(mode, D=None):
    drives = load_drives("config/paper_drives.yaml", NAMES)
    core = TACDController(drives, ControllerParams(mode="acd_observer"))
    qs, qds, qdds = REF.sample(0.0)      # a reference stamped 0 starts at the first state
    return core.step(0.001, Q, QD, 100 * QD, qs, qds, qdds, np.zeros(3), P, D, mode=mode)


def test_all_inputs_one_command_without_waiting(ctx):
    node, helper, ex, got, pubs = make(ctx, mode="acd_observer", input_timeout=30.0)
    pubs["ref"].publish(messages.reference_to_msg(REF))
    assert spin_until(ex, lambda: node.reference.ready)
    publish_state(pubs, 500_000_000)
    assert spin_until(ex, lambda: len(got) == 1)      # would take 30 s if it waited for the timeout
    spin_until(ex, lambda: False, 0.3)
    assert len(got) == 1 and node.degraded == 0
    np.testing.assert_allclose(got[0], expected("acd_observer", np.full(3, 3.0) / 100.0), rtol=1e-12)


def test_missing_observer_degrades_to_acd_with_warn(ctx):
    node, helper, ex, got, pubs = make(ctx, mode="acd_observer", input_timeout=0.5)
    pubs["ref"].publish(messages.reference_to_msg(REF))
    assert spin_until(ex, lambda: node.reference.ready)
    publish_state(pubs, 500_000_000, with_D=False)
    assert spin_until(ex, lambda: len(got) == 1)
    spin_until(ex, lambda: False, 0.3)
    assert len(got) == 1 and node.degraded == 1 and node.last_mode == "acd"
    assert np.all(np.isfinite(got[0]))
    np.testing.assert_allclose(got[0], expected("acd"), rtol=1e-12)
    st = node.statuses()[0]
    assert st.level == diagnostics.WARN and "degraded" in st.message


def test_no_reference_and_no_P_holds_position_in_pid(ctx):
    node, helper, ex, got, pubs = make(ctx, mode="acd_observer", input_timeout=0.5)
    publish_state(pubs, 1_000_000, with_P=False, with_D=False)
    assert spin_until(ex, lambda: len(got) == 1)
    assert node.last_mode == "pid"
    # holding q0 with q*' = 0: u = kD (0 - qd) (e = 0, integral 0)
    np.testing.assert_allclose(got[0], 0.4 * (0 - QD), rtol=1e-12)
    assert "no reference_trajectory" in node.statuses()[0].message


def test_bad_message_is_dropped_and_counted(ctx):
    node, helper, ex, got, pubs = make(ctx, mode="pid", input_timeout=0.1)
    bad = messages.arrays_to_joint_state(1_000_000, ["a", "b", "c"], Q, QD, np.zeros(3))
    pubs["/joint_states"].publish(bad)
    assert spin_until(ex, lambda: node.dropped == 1)
    assert got == []


def test_validate_parameters_names_the_field():
    with pytest.raises(ConfigError, match=r"mode: must be one of"):
        validate_parameters({"mode": "fast"})
    with pytest.raises(ConfigError, match=r"kp: must be >= 0"):
        validate_parameters({"kp": -1.0})
    with pytest.raises(ConfigError, match=r"typo: unknown key"):
        validate_parameters({"typo": 1})
    with pytest.raises(ConfigError, match=r"id_forgetting: must be <= 1"):
        validate_parameters({"id_forgetting": 1.5})
    with pytest.raises(ConfigError, match=r"id_forgetting: must be > 0"):
        validate_parameters({"id_forgetting": 0.0})
    with pytest.raises(ConfigError, match=r"arm_urdf: the arm's joints"):     # the inversion needs the same joints
        validate_parameters({"mode": "acd_observer_ff", "drives": "config/arm6_drives.yaml"})


def test_dead_observer_costs_one_timeout_then_no_waiting(ctx):
    """wait_for_all_inputs: the first state without D^ waits input_timeout, the next ones are
    answered at once (in the degraded mode) until a D^ message comes back."""
    node, helper, ex, got, pubs = make(ctx, mode="acd_observer", input_timeout=2.0)
    pubs["ref"].publish(messages.reference_to_msg(REF))
    assert spin_until(ex, lambda: node.reference.ready)
    publish_state(pubs, 500_000_000, with_D=False)
    assert spin_until(ex, lambda: len(got) == 1)          # after the 2 s timeout
    assert node._missing == {"D"}
    publish_state(pubs, 501_000_000, with_D=False)
    # answered as soon as its other inputs are in: no second 2 s wait (the spin gives up at 1 s)
    assert spin_until(ex, lambda: len(got) == 2, limit=1.0)
    assert node.last_mode == "acd"
    publish_state(pubs, 502_000_000, with_D=True)                     # the observer is back:
    assert spin_until(ex, lambda: len(got) == 3 and "D" not in node._missing)
    publish_state(pubs, 503_000_000, with_D=True)                     # waited for from now on
    assert spin_until(ex, lambda: len(got) == 4)
    assert node.last_mode == "acd_observer"
    node.destroy_node()
    helper.destroy_node()


def test_pid_mode_waits_for_every_input_by_default(ctx):
    """Lockstep: every mode runs the same pipeline, so idp/observer answer every state."""
    node, helper, ex, got, pubs = make(ctx, mode="pid", input_timeout=30.0)
    pubs["ref"].publish(messages.reference_to_msg(REF))
    assert spin_until(ex, lambda: node.reference.ready)
    publish_state(pubs, 500_000_000, with_P=False, with_D=False)
    spin_until(ex, lambda: False, 0.3)
    assert got == []                        # waiting for P and D^ although pid uses neither
    publish_state(pubs, 500_000_000, with_P=True, with_D=True)
    assert spin_until(ex, lambda: len(got) == 1) and node.degraded == 0
    node.destroy_node()
    helper.destroy_node()


def test_stale_state_is_dropped_not_a_reset(ctx):
    node, helper, ex, got, pubs = make(ctx, mode="pid", input_timeout=30.0, wait_for_all_inputs=False)
    publish_state(pubs, 2_000_000)
    assert spin_until(ex, lambda: len(got) == 1)
    publish_state(pubs, 1_000_000)
    assert spin_until(ex, lambda: node.dropped == 1)
    spin_until(ex, lambda: False, 0.2)
    assert len(got) == 1
    node.destroy_node()
    helper.destroy_node()


def test_one_future_stamp_does_not_silence_the_controller(ctx):
    """Issue 12 item 3: a /joint_states stamped 1e9 s in the future is dropped and counted; the
    next valid state is answered at once (before: every later state was dropped as not newer)."""
    node, helper, ex, got, pubs = make(ctx, mode="pid", input_timeout=30.0, wait_for_all_inputs=False)
    publish_state(pubs, 1_000_000)
    assert spin_until(ex, lambda: len(got) == 1)
    publish_state(pubs, 1_000_000 + 10 ** 18)                 # +1e9 s
    assert spin_until(ex, lambda: node.dropped == 1)
    publish_state(pubs, 2_000_000)
    assert spin_until(ex, lambda: len(got) == 2)
    assert node.stamps.counts["future"] == 1
    node.destroy_node()
    helper.destroy_node()


def test_disturbance_without_P_degrades_to_pid_not_nan(ctx):
    """Issue 12 item 6: D^ but no P in acd_observer: the PID's command (not NaN, not 0 V), and the
    log names the missing input."""
    node, helper, ex, got, pubs = make(ctx, mode="acd_observer", input_timeout=0.3)
    pubs["ref"].publish(messages.reference_to_msg(REF))
    assert spin_until(ex, lambda: node.reference.ready)
    publish_state(pubs, 500_000_000, with_P=False, with_D=True)
    assert spin_until(ex, lambda: len(got) == 1)
    assert node.last_mode == "pid" and node.nonfinite == 0
    np.testing.assert_allclose(got[0], expected("pid"), rtol=1e-12)
    assert np.any(np.abs(got[0]) > 0)
    node.destroy_node()
    helper.destroy_node()


def core_command(dt, P_, D_, mode="acd_observer"):
    """The core's command for the test state with these inputs (independent of the node)."""
    drives = load_drives("config/paper_drives.yaml", NAMES)
    core = TACDController(drives, ControllerParams(mode="acd_observer"))
    qs, qds, qdds = REF.sample(0.0)
    return core.step(dt, Q, QD, 100 * QD, qs, qds, qdds, np.zeros(3), P_, D_, mode=mode)


def publish_inputs(pubs, stamp, P_=None, D_=None):
    if P_ is not None:
        pubs["/idp/torques"].publish(messages.arrays_to_joint_state(stamp, NAMES, effort=P_))
    if D_ is not None:
        pubs["/observer/disturbance"].publish(messages.arrays_to_joint_state(stamp, NAMES, effort=D_))


def test_realtime_state_waits_for_its_own_inputs(ctx):
    """Issue 8: in real time a state whose P and D^ are not in yet waits for them (at most
    input_wait x control_period, here 1 s) instead of using the previous state's; the command
    is the core's with the state's own inputs, and their age is 0."""
    node, helper, ex, got, pubs = make(ctx, mode="acd_observer", timing="realtime", control_period=1.0,
                                       input_wait=1.0, delay_compensation=False)
    pubs["ref"].publish(messages.reference_to_msg(REF))
    assert spin_until(ex, lambda: node.reference.ready)
    old_P, old_D = P + 5.0, np.full(3, -7.0)
    publish_inputs(pubs, 400_000_000, old_P, old_D)          # the previous state's inputs
    assert spin_until(ex, lambda: "P" in node._fresh_inputs.latest and "D" in node._fresh_inputs.latest)
    pubs["/joint_states"].publish(messages.arrays_to_joint_state(500_000_000, NAMES, Q, QD, np.zeros(3)))
    assert spin_until(ex, lambda: node._fresh_inputs.pending is not None)
    assert got == []                                          # waiting, not answered from the old ones
    publish_inputs(pubs, 500_000_000, P, np.full(3, 3.0))
    assert spin_until(ex, lambda: len(got) == 1)
    assert node._fresh_inputs.waited_out == 0 and node.degraded == 0
    assert node.ages["P"].max == 0.0 and node.ages["D"].max == 0.0
    np.testing.assert_allclose(got[0], core_command(1.0, P, np.full(3, 3.0) / 100.0), rtol=1e-12)
    assert not np.allclose(got[0], core_command(1.0, old_P, old_D / 100.0))
    node.destroy_node()
    helper.destroy_node()


def test_realtime_default_answers_at_once_from_the_previous_inputs(ctx):
    """The default input_wait (0): a state whose own P and D^ are not in is answered from the
    freshest (one state old, the ages say so) without a wait: nothing waited out, nothing
    marked late, the command the core's on the older inputs."""
    node, helper, ex, got, pubs = make(ctx, mode="acd_observer", timing="realtime", control_period=1.0,
                                       max_input_age=5.0, delay_compensation=False)
    assert node.params["input_wait"] == 0.0
    pubs["ref"].publish(messages.reference_to_msg(REF))
    assert spin_until(ex, lambda: node.reference.ready)
    D_old = np.full(3, -7.0)
    publish_inputs(pubs, 1_000_000_000, P, D_old)
    assert spin_until(ex, lambda: "D" in node._fresh_inputs.latest and "P" in node._fresh_inputs.latest)
    pubs["/joint_states"].publish(messages.arrays_to_joint_state(2_000_000_000, NAMES, Q, QD, np.zeros(3)))
    assert spin_until(ex, lambda: len(got) == 1)
    assert node._fresh_inputs.waited_out == 0 and node._fresh_inputs.late == set()
    assert node.ages["D"].max == pytest.approx(1.0) and node.ages["P"].max == pytest.approx(1.0)
    np.testing.assert_allclose(got[0], core_command(1.0, P, D_old / 100.0), rtol=1e-12)
    node.destroy_node()
    helper.destroy_node()


def test_realtime_wait_ends_then_a_late_input_is_not_waited_for(ctx):
    """A D^ that misses the wait: the state is answered from the freshest D^ (one state old,
    its age counted) when the wait ends; the next states do not wait for D^ again until a D^
    comes ahead of its state (a dead observer costs one wait, not one per state)."""
    node, helper, ex, got, pubs = make(ctx, mode="acd_observer", timing="realtime", control_period=1.0,
                                       input_wait=0.2, max_input_age=5.0, delay_compensation=False)
    pubs["ref"].publish(messages.reference_to_msg(REF))
    assert spin_until(ex, lambda: node.reference.ready)
    D_old = np.full(3, -7.0)
    publish_inputs(pubs, 1_000_000_000, P, D_old)
    assert spin_until(ex, lambda: "D" in node._fresh_inputs.latest and "P" in node._fresh_inputs.latest)
    publish_inputs(pubs, 2_000_000_000, P)                    # P of the state, no D^
    assert spin_until(ex, lambda: node._fresh_inputs.latest["P"][0] == 2_000_000_000)
    pubs["/joint_states"].publish(messages.arrays_to_joint_state(2_000_000_000, NAMES, Q, QD, np.zeros(3)))
    assert spin_until(ex, lambda: len(got) == 1)              # after the 0.2 s wait
    assert node._fresh_inputs.waited_out == 1 and node._fresh_inputs.late == {"D"}
    assert node.ages["D"].max == pytest.approx(1.0)
    np.testing.assert_allclose(got[0], core_command(1.0, P, D_old / 100.0), rtol=1e-12)
    publish_inputs(pubs, 3_000_000_000, P)
    assert spin_until(ex, lambda: node._fresh_inputs.latest["P"][0] == 3_000_000_000)
    pubs["/joint_states"].publish(messages.arrays_to_joint_state(3_000_000_000, NAMES, Q, QD, np.zeros(3)))
    assert spin_until(ex, lambda: len(got) == 2)
    assert node._fresh_inputs.waited_out == 1                               # answered without a second wait
    publish_inputs(pubs, 4_000_000_000, P, np.full(3, 3.0))   # D^ ahead of its state: waited for again
    assert spin_until(ex, lambda: node._fresh_inputs.latest["D"][0] == 4_000_000_000)
    assert node._fresh_inputs.late == set()
    node.destroy_node()
    helper.destroy_node()


def test_realtime_delay_compensation_predicts_the_state_to_when_the_command_acts(ctx):
    """delay_compensation: a state 0.2 s old (wall clock) when its command is computed is
    predicted 0.2 s (+ command_transport 0.05 s) ahead with the reference's acceleration and
    the reference sampled there: the command equals the core's on the predicted state."""
    a = np.array([0.4, -0.3, 0.2])
    ref = JointReference(NAMES, [0.0, 2.0], [Q, Q + 0.8 * a], [QD, QD + 2.0 * a], [a, a])
    node, helper, ex, got, pubs = make(ctx, mode="acd_observer", timing="realtime", control_period=1.0,
                                       input_wait=0.0, command_transport=0.05)
    pubs["ref"].publish(messages.reference_to_msg(ref))
    assert spin_until(ex, lambda: node.reference.ready)
    stamp = time.time_ns() - 200_000_000
    publish_inputs(pubs, stamp, P, np.full(3, 3.0))
    assert spin_until(ex, lambda: "P" in node._fresh_inputs.latest and "D" in node._fresh_inputs.latest)
    pubs["/joint_states"].publish(messages.arrays_to_joint_state(stamp, NAMES, Q, QD, np.zeros(3)))
    assert spin_until(ex, lambda: len(got) == 1)
    lead = node.leads.max
    assert 0.25 <= lead < 0.25 + 5.0                         # 0.2 s old + 0.05 s, plus the test's delivery
    qs, qds, qdds = ref.sample(lead)
    qp, qdp = Q + lead * QD + 0.5 * lead ** 2 * a, QD + lead * a
    drives = load_drives("config/paper_drives.yaml", NAMES)
    core = TACDController(drives, ControllerParams(mode="acd_observer"))
    want = core.step(1.0, qp, qdp, 100 * qdp, qs, qds, qdds, np.zeros(3), P, np.full(3, 3.0) / 100.0)
    np.testing.assert_allclose(got[0], want, rtol=1e-9)
    node.destroy_node()
    helper.destroy_node()
