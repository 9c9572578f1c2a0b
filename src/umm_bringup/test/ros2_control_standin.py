"""A drive stack written the way ros2_control runs one, for the integration tests: a
controller_manager-style update loop at a fixed rate on the wall clock (read the hardware,
``joint_state_broadcaster`` publishes ``/joint_states`` with position / velocity / effort per
named joint, ``forward_command_controller`` writes the latest ``/forward_command_controller/commands``
to the hardware, held until the next one), and a current-mode amplifier as the hardware.

Nothing umm-specific on the wire: no ``/drive_states``, no ``/sim/ground_truth``, no ``/clock``,
no stamp in the commands. The hardware is umm's plant core (umm_sim.simulation.Simulation in
``command_interface: current``), used as a physics library only.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

COMMANDS = "/forward_command_controller/commands"


class Ros2ControlStandIn(Node):
    """The controller_manager's cycle every ``sim.dt`` s of wall time: read the hardware, the
    controllers' update, write: ``forward_command_controller`` writes the last command it got
    (A, joint order of its ``joints`` parameter = the message's positions), held for the cycle;
    ``joint_state_broadcaster`` publishes /joint_states (effort = the measured current in A, as
    a current-mode amplifier reports it) every ``broadcast_every`` cycles (its own, lower
    ``update_rate``, as ros2_control allows per controller)."""

    def __init__(self, sim, q0, broadcast_every: int = 1, **kwargs):
        super().__init__("ros2_control_node", **kwargs)
        self.sim = sim
        self.broadcast_every = int(broadcast_every)
        self.q0 = np.asarray(q0, dtype=float)
        self.names = list(sim.joint_names)
        self.command = np.zeros(sim.n)
        self.commands_received = 0
        self.bad_commands = 0
        self.missed = 0            # periods integrated late (the update loop overran)
        self.realtime_priority = None
        self.states = []           # (stamp ns, q) of every published state, for the test's own analysis
        self.done = threading.Event()
        self.pub = self.create_publisher(JointState, "/joint_states", 10)
        self.create_subscription(Float64MultiArray, COMMANDS, self._on_command, 10)
        self._thread = None

    def _on_command(self, msg: Float64MultiArray) -> None:
        data = np.asarray(msg.data, dtype=float)
        if data.shape != (self.sim.n,) or not np.isfinite(data).all():
            self.bad_commands += 1     # forward_command_controller ignores a wrong-sized command
            return
        self.command = data
        self.commands_received += 1

    def start(self) -> None:
        self.sim.start(self.q0)
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def _publish(self) -> None:
        p = self.sim.plant
        stamp = self.get_clock().now().nanoseconds
        msg = JointState()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        msg.name = self.names
        msg.position = p.q.tolist()
        msg.velocity = p.qd.tolist()
        msg.effort = p.current.tolist()
        self.states.append((stamp, p.q.copy()))
        self.pub.publish(msg)

    def _loop(self) -> None:
        # as ros2_control's controller_manager does when it may: its update thread at
        # SCHED_FIFO priority 50 (else it stays a normal thread)
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
            self.realtime_priority = True
        except (AttributeError, PermissionError, OSError):
            self.realtime_priority = False
        dt = self.sim.dt
        t0 = time.monotonic()
        k = 0
        self._publish()
        while not self.sim.finished and self.context.ok():
            pause = t0 + (k + 1) * dt - time.monotonic()
            if pause > 0:
                time.sleep(pause)
            periods = max(1, min(int((time.monotonic() - t0) / dt) - k, self.sim.steps - k))
            self.missed += periods - 1
            self.sim.step_held([(periods * self.sim.steps_per_period, self.command.copy())], periods)
            before, k = k, k + periods
            if k // self.broadcast_every > before // self.broadcast_every or self.sim.finished:
                self._publish()
        self.done.set()


def main(argv=None) -> int:
    """The stand-in as a process of its own (the drive stack is another computer's, in the
    end): ``python ros2_control_standin.py --scenario S --drives D --q0 a,b,c --out result.json``
    in the domain of ROS_DOMAIN_ID; waits for the stack (``--subscribers`` on /joint_states
    and a publisher of the commands), runs the scenario once in real time, writes the states
    it published and its counters to ``--out``."""
    import rclpy

    from umm_common.runtime import make_executor

    from umm_scenario.scenario import load_scenario
    from umm_sim.simulation import Simulation

    ap = argparse.ArgumentParser()
    ap.add_argument("--scenario", required=True)
    ap.add_argument("--drives", required=True)
    ap.add_argument("--q0", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--subscribers", type=int, default=3)
    ap.add_argument("--broadcast-every", type=int, default=1)
    a = ap.parse_args(argv)
    sys.setswitchinterval(2e-4)      # the update thread waits at most 0.2 ms for the GIL
    sim = Simulation(load_scenario(a.scenario), drives_file=a.drives, command_interface="current")
    rclpy.init(args=[])
    node = Ros2ControlStandIn(sim, [float(x) for x in a.q0.split(",")], broadcast_every=a.broadcast_every)
    ex = make_executor("events")
    ex.add_node(node)
    end = time.monotonic() + 60
    while time.monotonic() < end and not (node.count_subscribers("/joint_states") >= a.subscribers
                                          and node.count_publishers(COMMANDS) >= 1):
        ex.spin_once(timeout_sec=0.05)
    time.sleep(0.5)
    node.start()
    end = time.monotonic() + 120
    while not node.done.is_set() and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    with open(a.out, "w", encoding="utf-8") as f:
        json.dump({"stamps": [s for s, _ in node.states], "q": [q.tolist() for _, q in node.states],
                   "missed": node.missed, "commands": node.commands_received, "bad": node.bad_commands,
                   "done": node.done.is_set(), "realtime_priority": node.realtime_priority}, f)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
