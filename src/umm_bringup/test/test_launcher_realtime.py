"""The launcher's real-time and composed deployments end to end (issue 8): every node through
its entry point (composed: the recorder in the nodes' process), the bag checked. Functional checks only (the
loop closes: the arm follows the circle; every published state recorded), no timed assertion."""
import os
from pathlib import Path

import numpy as np
import pytest
from mcap_ros2.reader import read_ros2_messages

from umm_bringup import launcher
from umm_bringup.inprocess import short_scenario

ROOT = Path(__file__).resolve().parents[3]


@pytest.mark.parametrize("composed,period", [(False, 0.004), (True, 0.001)], ids=["processes", "composed"])
def test_realtime_run_through_the_launcher(tmp_path, composed, period):
    """Separate processes at 250 Hz, composed at 1 kHz: the rates where each closes the loop on
    a 2-core machine (docs/performance.md)."""
    import yaml
    sc = short_scenario(str(ROOT / "config/scenarios/paper_circle.yaml"), 1.0, str(tmp_path / "sc"))
    data = yaml.safe_load(open(sc))
    data["control_period"] = period
    with open(sc, "w") as f:
        yaml.safe_dump(data, f)
    res = launcher.run(sc, "acd_observer_ff", run_name="rt", bags_dir=str(tmp_path / "bags"), domain_id=63,
                       progress=False, realtime=True, composed=composed)
    assert " done: " in res.sim_summary and "missed_periods=" in res.sim_summary
    missed = int(res.sim_summary.split("missed_periods=")[1].split()[0])
    states = int(round(1.0 / period)) + 1 - missed
    rows, labels, cmds = [], None, 0
    for f in sorted(Path(res.bag).glob("*.mcap")):
        for m in read_ros2_messages(str(f), topics=["/sim/ground_truth", "/drive_commands", "/clock"]):
            if m.channel.topic == "/sim/ground_truth":
                labels = labels or m.ros_msg.layout.dim[0].label.split(",")
                rows.append(list(m.ros_msg.data))
            elif m.channel.topic == "/drive_commands":
                cmds += 1
            else:
                pytest.fail("a real-time run publishes no /clock")
    assert len(rows) == states                       # every published state in the bag
    assert cmds > 0.5 * states                       # the controller answered (freshest state)
    gt = np.array(rows)
    t = gt[:, labels.index("t")]
    tool = gt[:, [labels.index(k) for k in ("tool_x", "tool_y", "tool_z")]]
    ref = np.column_stack([0.3 * np.sin(1.5 * t) + 0.4, 0.3 * np.cos(1.5 * t) + 0.4, np.full_like(t, 0.01)])
    err = 1e3 * np.linalg.norm(tool - ref, axis=1)[t >= 0.5]
    assert np.max(err) < 100.0, f"max tool error {np.max(err):.1f} mm: the loop did not close"
    if composed:
        assert os.path.isfile(os.path.join(res.bag, "logs", "composed.yaml"))
        # the recorder ran in the nodes' process (fed by call), not as a process of its own
        assert not os.path.exists(os.path.join(res.bag, "logs", "recorder_node.log"))
        assert "recorder_node" in yaml.safe_load(open(os.path.join(res.bag, "logs", "composed.yaml")))
