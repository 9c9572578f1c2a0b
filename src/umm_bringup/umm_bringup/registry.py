"""The nodes of a run, defined once: name -> (package, module, class), in start order (the
recorder first, the simulator last). The launcher, the in-process runner and the composed
container all read it."""
from __future__ import annotations

import importlib

NODES = {
    "recorder_node": ("umm_bringup", "umm_bringup.recorder_node", "RecorderNode"),
    "reference_node": ("umm_controller", "umm_controller.reference_node", "ReferenceNode"),
    "idp_node": ("umm_dynamics", "umm_dynamics.idp_node", "IdpNode"),
    "observer_node": ("umm_observer", "umm_observer.observer_node", "ObserverNode"),
    "controller_node": ("umm_controller", "umm_controller.controller_node", "ControllerNode"),
    "sim_node": ("umm_sim", "umm_sim.sim_node", "SimNode"),
}

#: The managed (lifecycle) nodes, umm_common.lifecycle, in activation order (the simulator last):
#: the launcher starts them with ``autostart: false`` and drives their transitions.
MANAGED = ("idp_node", "observer_node", "controller_node", "sim_node")


def node_class(name: str):
    """The rclpy Node class of a node of the registry."""
    _package, module, cls = NODES[name]
    return getattr(importlib.import_module(module), cls)

#: ``NODE:KEY:=VALUE`` overrides of a real-time run (launcher ``--realtime``, the experiment's
#: real-time runs, benchmarks/bench_realtime.py): the plant on the wall clock, waiting for no
#: command (the controller answers each state at once from the freshest P and D^, its
#: input_wait 0; the observer waits at most input_wait x the period for the state's own P), no
#: /clock, every node on ROS (wall) time, the observer's analysis residual off the per-step path
#: (one message per step per producer), and the processes on SCHED_FIFO (``realtime_priority``;
#: normal scheduling where the system refuses it): the simulator (the drives) at 50,
#: controller_manager's default ``thread_priority``; the controller next, so that it answers a
#: state before idp and observer compute theirs (in separate processes they all wake on the same
#: state, and the controller uses their previous one); then idp and observer; the recorder last,
#: above everything else on the machine. A composed process takes the highest.
REALTIME_PRIORITY = 50
REALTIME_PRIORITIES = {"sim_node": REALTIME_PRIORITY, "controller_node": REALTIME_PRIORITY - 1,
                       "idp_node": REALTIME_PRIORITY - 5, "observer_node": REALTIME_PRIORITY - 5,
                       "recorder_node": REALTIME_PRIORITY - 10}
REALTIME_OVERRIDES = (
    "sim_node:mode:=realtime", "controller_node:timing:=realtime", "observer_node:timing:=realtime",
    "idp_node:timing:=realtime", "observer_node:publish_residual:=false",
    # RK4 steps of at most 0.5 ms over each held command's span (commands still act on the
    # 0.1 ms grid): 7.8e-7 rad from the 1e-5 s reference, the plant 2.2x cheaper (bench_sim;
    # 1 ms: 1.1e-5 rad, over the plant's 1e-5 bound)
    "sim_node:integration_step:=0.0005",
    # (the angle filter's drive-command model stays on: in timing realtime observer_node switches
    # to each command at its arrival inside the interval, docs/observer.md "In real time"; the
    # worst diagnosis NRMS of the composed full circle with / without it, five runs each: 1 ms
    # 5.8 / 5.7 %, 2 ms 13.9 / 14.2 %, 4 ms 15.8 / 20.8 %; the whole-interval model read better
    # at 2 ms, 10.3 %: open, same section)
) + tuple(f"{n}:realtime_priority:={p}" for n, p in REALTIME_PRIORITIES.items()) + tuple(
    f"{n}:use_sim_time:=false" for n in ("idp_node", "observer_node", "controller_node", "reference_node",
                                         "recorder_node"))
