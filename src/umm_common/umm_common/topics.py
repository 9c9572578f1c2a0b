"""Topic names and QoS profiles of the topic contract (docs/topics.md), defined once.

Names are relative, so a whole stack can be namespaced (``--ros-args -r __ns:=/left``) and two
arms run side by side in one domain; ``/clock`` and ``/diagnostics`` stay absolute as in every
ROS 2 system (a namespaced stack in sim time remaps ``/clock``, the launcher does it).
Each name can also be remapped (``-r joint_states:=/my_arm/joint_states``).
"""
from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

CLOCK = "/clock"
DIAGNOSTICS = "/diagnostics"
JOINT_STATES = "joint_states"
DRIVE_STATES = "drive_states"
DRIVE_COMMANDS = "drive_commands"
GROUND_TRUTH = "sim/ground_truth"
REFERENCE_TRAJECTORY = "reference_trajectory"
REFERENCE_PATH = "reference_path"
IDP_TORQUES = "idp/torques"
DISTURBANCE = "observer/disturbance"
DIAGNOSIS_ESTIMATE = "observer/diagnosis"
RESIDUAL = "observer/residual"

#: History depth of the per-step topics. Deep enough that a subscriber starved of CPU for
#: ~100 ms (the recorder on a loaded 2-core machine) loses nothing; the cost is memory only.
STATE_DEPTH = 100


def state_qos() -> QoSProfile:
    """Reliable, volatile, keep last STATE_DEPTH: every per-step topic, both ends."""
    return QoSProfile(depth=STATE_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)


def latched_qos() -> QoSProfile:
    """Reliable, transient local, depth 1: the reference topics, so a node that starts later
    still gets the reference."""
    return QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL, history=HistoryPolicy.KEEP_LAST)


def clock_qos() -> QoSProfile:
    """/clock as rosgraph publishes it: best effort, depth 1."""
    return QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST)


def freshest_qos() -> QoSProfile:
    """Reliable, keep last 1: what a real-time consumer of the per-step topics subscribes with
    (controller, observer, idp in ``timing: realtime``). A node that fell behind takes the
    newest state, not a backlog of old ones (a command for a state 100 ms old is worse than
    none); every message still reaches the recorder, which keeps its own deep queue."""
    return QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST)
