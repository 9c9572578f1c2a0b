"""Two complete stacks in two namespaces in one ROS domain: no cross-talk (issue 11).

Each stack's simulator must see exactly one command per state from its own controller, and
each arm must follow the circle as a lone stack does; if topics leaked between /left and
/right, a simulator would get two commands per state (lockstep pairing broken: timeouts,
rejected or skipped states) and the tool error would blow up."""
import os

import numpy as np
import pytest

from umm_bringup.inprocess import run_stacks, short_scenario

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..", ".."))


@pytest.fixture(scope="module")
def short_circle(tmp_path_factory):
    return short_scenario(os.path.join(ROOT, "config/scenarios/paper_circle.yaml"), 0.3,
                          str(tmp_path_factory.mktemp("ns")))


def test_two_namespaced_stacks_in_one_domain(short_circle):
    seen = {}

    def keep(stacks):
        for ns, nodes in stacks.items():
            sim, ctl = nodes["sim_node"], nodes["controller_node"]
            t = sim.sim.k * sim.sim.dt
            ref = np.array([0.3 * np.sin(1.5 * t) + 0.4, 0.3 * np.cos(1.5 * t) + 0.4, 0.01])
            seen[ns] = {"counters": sim.counters(), "published": ctl.published, "steps": sim.sim.steps,
                        "topic": sim.joint_pub.topic_name, "cmd_topic": ctl.pub.topic_name,
                        "tool_error_mm": 1e3 * float(np.linalg.norm(sim.sim.plant.tool_position() - ref)),
                        "diag": sim.diag_pub.topic_name, "status": ctl.statuses()[0].name}

    summaries = run_stacks(short_circle, "acd_observer", ["left", "right"], domain_id=66, keep=keep)
    assert set(summaries) == {"left", "right"}
    for ns in ("left", "right"):
        s = seen[ns]
        c = s["counters"]
        assert s["topic"] == f"/{ns}/joint_states" and s["cmd_topic"] == f"/{ns}/drive_commands"
        assert s["diag"] == "/diagnostics" and s["status"] == f"{ns}/controller_node: control"
        assert c["steps"] == s["steps"] == 300
        # the answer to the final state comes after the run ended: ignored, as in a lone stack
        assert c["timeouts"] == 0 and c["rejected"] == 0 and c["ignored"] <= 1, c
        assert s["published"] == s["steps"] + 1           # one command per state, from its own controller
        assert s["tool_error_mm"] < 5.0, s
