"""Managed nodes (umm_common.lifecycle), through the standard lifecycle services as the
launcher and ros2_control's tools drive them: every state, a failing configure, deactivate
mid-run -> the safe output on the next period, and the launcher's refusal of a command
interface the drives file cannot support."""
import os
import time

import numpy as np
import pytest
import rclpy
import yaml
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetState
from rclpy.parameter import Parameter
from std_msgs.msg import Float64MultiArray

from umm_bringup import launcher
from umm_bringup.inprocess import parameters
from umm_bringup.registry import MANAGED, node_class
from umm_common.config import ConfigError
from umm_common.runtime import make_executor

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
CIRCLE = os.path.join(ROOT, "config/scenarios/paper_circle.yaml")
DRIVES = os.path.join(ROOT, "config/paper_drives.yaml")


@pytest.fixture
def ctx():
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=57)
    yield context
    rclpy.try_shutdown(context=context)


def _call(ex, client, request, limit=10.0):
    assert client.wait_for_service(timeout_sec=limit)
    fut = client.call_async(request)
    end = time.monotonic() + limit
    while not fut.done() and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.02)
    assert fut.done()
    return fut.result()


class Lifecycle:
    """get_state / change_state of one node, from a client node of the same executor."""

    def __init__(self, ex, helper, name):
        self.ex = ex
        self.get = helper.create_client(GetState, f"/{name}/get_state")
        self.change = helper.create_client(ChangeState, f"/{name}/change_state")

    def state(self) -> str:
        return _call(self.ex, self.get, GetState.Request()).current_state.label

    def __call__(self, transition: int) -> bool:
        req = ChangeState.Request()
        req.transition.id = transition
        return _call(self.ex, self.change, req).success


@pytest.mark.parametrize("name", MANAGED)
def test_every_state_through_the_services(ctx, name):
    """unconfigured (nothing created) -> inactive (publishers exist, nothing published) ->
    active -> inactive -> unconfigured (everything destroyed) -> configure again -> finalized."""
    cls = node_class(name)
    overrides = [Parameter("autostart", value=False)]
    if name == "sim_node":
        overrides.append(Parameter("scenario", value=CIRCLE))
    node = cls(context=ctx, parameter_overrides=overrides)
    helper = rclpy.create_node("lifecycle_test", context=ctx)
    ex = make_executor("single", ctx)
    ex.add_node(node)
    ex.add_node(helper)
    lc = Lifecycle(ex, helper, name)
    try:
        assert lc.state() == "unconfigured"
        base = len(list(node.publishers))      # the lifecycle's own transition_event, /rosout, ...
        assert not node.configured and not node.active
        assert lc(Transition.TRANSITION_CONFIGURE) and lc.state() == "inactive"
        configured = len(list(node.publishers))
        assert configured > base and node.configured and not node.active
        assert lc(Transition.TRANSITION_ACTIVATE) and lc.state() == "active" and node.active
        assert lc(Transition.TRANSITION_DEACTIVATE) and lc.state() == "inactive" and not node.active
        assert lc(Transition.TRANSITION_CLEANUP) and lc.state() == "unconfigured"
        assert len(list(node.publishers)) == base and not node.configured
        assert lc(Transition.TRANSITION_CONFIGURE) and lc.state() == "inactive"
        assert len(list(node.publishers)) == configured          # the same entities again, not twice
        assert lc(Transition.TRANSITION_INACTIVE_SHUTDOWN) and lc.state() == "finalized"
    finally:
        ex.shutdown()
        node.destroy_node()
        helper.destroy_node()


def test_failing_configure_names_the_file_and_starts_nothing(ctx, tmp_path):
    """A drives file that does not exist: configure fails with the file named, the node stays
    unconfigured with nothing created; with autostart the constructor raises the ConfigError."""
    from umm_controller.controller_node import ControllerNode
    missing = str(tmp_path / "no_such_drives.yaml")
    node = ControllerNode(context=ctx, parameter_overrides=[Parameter("autostart", value=False),
                                                            Parameter("drives", value=missing)])
    helper = rclpy.create_node("lifecycle_test", context=ctx)
    ex = make_executor("single", ctx)
    ex.add_node(node)
    ex.add_node(helper)
    lc = Lifecycle(ex, helper, "controller_node")
    try:
        base = len(list(node.publishers)), len(list(node.subscriptions)), len(list(node.timers))
        assert lc(Transition.TRANSITION_CONFIGURE) is False
        assert lc.state() == "unconfigured"
        assert (len(list(node.publishers)), len(list(node.subscriptions)), len(list(node.timers))) == base
        assert isinstance(node.config_error, ConfigError) and missing in str(node.config_error)
        assert "file not found" in str(node.config_error)
    finally:
        ex.shutdown()
        node.destroy_node()
        helper.destroy_node()
    with pytest.raises(ConfigError, match="no_such_drives.yaml"):
        ControllerNode(context=ctx, parameter_overrides=[Parameter("drives", value=missing)])


def test_deactivate_mid_run_gives_the_safe_output_on_the_next_period(ctx):
    """A lockstep circle in one process; after 300 steps the controller is deactivated: every
    later state is answered (one command per state, the plant steps on) with 0, and the plant
    applies 0 from the very next period; activated again, the control law is back."""
    specs, _sc = launcher.plan(CIRCLE, "acd_observer", "/tmp/umm_lifecycle_unused")
    specs = launcher.without_recorder(specs)
    nodes = {s.name: node_class(s.name)(context=ctx, parameter_overrides=parameters(s)) for s in specs}
    helper = rclpy.create_node("lifecycle_test", context=ctx)
    got = []
    helper.create_subscription(Float64MultiArray, "/drive_commands", lambda m: got.append(np.array(m.data)), 100)
    ex = make_executor("events", ctx)
    for n in list(nodes.values()) + [helper]:
        ex.add_node(n)
    sim, ctrl = nodes["sim_node"], nodes["controller_node"]
    try:
        end = time.monotonic() + 60
        while sim.sim.k < 300 and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)
        assert sim.sim.k >= 300
        assert np.abs(sim.sim.u_applied).max() > 1e-3          # the control law at work
        timeouts = sim.timeouts
        ctrl.trigger_deactivate()
        k_off = sim.sim.k
        applied = []
        while sim.sim.k < k_off + 100 and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)
            applied.append((sim.sim.k, sim.sim.u_applied.copy()))
        # u_applied at state k is the command of the step k-1 -> k. State k_off's own answer may
        # have been in flight at the deactivation; every later state is answered with 0: from
        # k_off + 1 -> k_off + 2 on, the plant applies 0
        after = [u for k, u in applied if k >= k_off + 2]
        assert after and all(np.all(u == 0.0) for u in after)
        assert ctrl.safe_commands >= 99 and sim.timeouts == timeouts      # answered every state, no watchdog
        ctrl.trigger_activate()
        k_on = sim.sim.k
        while sim.sim.k < k_on + 50 and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)
        assert np.abs(sim.sim.u_applied).max() > 1e-3
        for _ in range(20):
            ex.spin_once(timeout_sec=0.01)
        assert sim.rejected == 0
    finally:
        ex.shutdown()
        for n in list(nodes.values()) + [helper]:
            n.destroy_node()


def test_current_interface_without_the_current_loop_is_refused_before_anything_starts(tmp_path, no_start):
    """The drives file has no current_bandwidth: a current-mode controller or simulator is a
    ConfigError naming the parameter and the drives file, from the launcher's plan."""
    data = yaml.safe_load(open(DRIVES))
    del data["defaults"]["current_bandwidth"]
    drives = tmp_path / "drives_without_current_loop.yaml"
    drives.write_text(yaml.safe_dump(data))
    sc = yaml.safe_load(open(CIRCLE))
    sc["drives"] = str(drives)
    sc["arm"] = {k: os.path.join(ROOT, v) for k, v in sc["arm"].items()}
    scenario = tmp_path / "circle.yaml"
    scenario.write_text(yaml.safe_dump(sc))
    for node in ("controller_node", "sim_node"):
        with pytest.raises(ConfigError) as e:
            launcher.run(str(scenario), "acd_observer", bags_dir=str(tmp_path / "bags"),
                         extra=[f"{node}:command_interface:=current"])
        msg = str(e.value)
        assert f"{node}.ros__parameters.command_interface" in msg and "current_bandwidth" in msg
        assert str(drives) in msg, msg


def test_controller_and_simulator_must_use_the_same_interface(no_start):
    """A current-mode controller against a voltage-mode simulator would have its amperes read as
    volts: refused before anything starts, naming both parameters."""
    with pytest.raises(ConfigError) as e:
        launcher.run(CIRCLE, "acd_observer", bags_dir="/tmp/umm_lifecycle_unused",
                     extra=["controller_node:command_interface:=current"])
    msg = str(e.value)
    assert "sim_node.ros__parameters.command_interface" in msg and "controller_node commands 'current'" in msg
