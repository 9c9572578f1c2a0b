"""Offline replay (umm_observer.replay) and the report on a bag without /sim/ground_truth.

One short lockstep run of the paper circle (2.3 s: the friction rise at 2 s is detected) is
recorded in-process; the references are what the nodes published online (the replay must
reproduce them) and the simulator's ground truth (the report without it must agree)."""
import os
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader

from umm_bringup import report as R
from umm_bringup.bag import copy_bag
from umm_bringup.inprocess import run_in_process, short_scenario
from umm_observer import replay as RP

ROOT = Path(__file__).resolve().parents[3]
CIRCLE = str(ROOT / "config/scenarios/paper_circle.yaml")


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    d = tmp_path_factory.mktemp("replay")
    sc = short_scenario(CIRCLE, 2.3, str(d / "scenarios"))
    bag = d / "circle"
    run_in_process(sc, "acd_observer", run_dir=str(bag), executor="events", domain_id=45)
    return bag


def joint_series(bag, topic):
    """{stamp ns: (position, velocity, effort)} of a JointState topic, decoded by rosbags (not
    the replay's codec)."""
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    out = {}
    for f in sorted(Path(bag).glob("*.mcap")):
        with open(f, "rb") as fh:
            for _s, _c, m in make_reader(fh).iter_messages(topics=[topic]):
                msg = ts.deserialize_cdr(m.data, "sensor_msgs/msg/JointState")
                out[msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec] = (
                    np.array(msg.position), np.array(msg.velocity), np.array(msg.effort))
    return out


def max_difference(a, b):
    assert sorted(a) == sorted(b), f"stamps differ: {len(a)} vs {len(b)}"
    return max(max((np.max(np.abs(x - y)) if x.size else 0.0) for x, y in zip(a[k], b[k])) for k in a)


def alarm_edges(bag):
    run = R.read_bag(str(bag))
    return {j: R.detection_summary(*R.alarm_levels(run, j)[:1], None, R.alarm_levels(run, j)[1])["rising_edges"]
            for j in run.joint_names}


def test_replay_reproduces_the_online_estimates(recorded, tmp_path):
    out = tmp_path / "replayed"
    res = RP.replay(str(recorded), str(out))
    assert res.p_source == "recorded" and res.states == 2301 and res.p_fallbacks == 0 and res.dropped == 0
    for topic in ("/observer/disturbance", "/observer/diagnosis", "/observer/residual"):
        assert max_difference(joint_series(recorded, topic), joint_series(out, topic)) <= 1e-9, topic
    # the detector's alarms: the same rising edges as the node's statuses on /diagnostics
    online, offline = alarm_edges(recorded), alarm_edges(out)
    assert any(online.values()), "the run should raise the friction alarm after t = 2 s"
    assert online.keys() == offline.keys()
    for j in online:
        np.testing.assert_allclose(offline[j], online[j], atol=1e-9)
    # every other topic copied as it was
    assert max_difference(joint_series(recorded, "/joint_states"), joint_series(out, "/joint_states")) == 0.0
    rec = yaml.safe_load((out / "replay.yaml").read_text())
    assert rec["parameters"]["K"] == 10.0 and rec["p_source"] == "recorded"
    assert (out / "inputs" / "observer_node.yaml").is_file() and (out / "launch.yaml").is_file()


def test_replay_without_idp_torques_computes_P_as_idp_node_did(recorded, tmp_path):
    bare = tmp_path / "no_idp"
    copy_bag(str(recorded), str(bare), exclude=("/idp/torques", "/observer/disturbance", "/observer/diagnosis",
                                                "/observer/residual"))
    out = tmp_path / "replayed"
    res = RP.replay(str(bare), str(out))
    assert res.p_source == "computed" and res.p_fallbacks == 0
    # P against the one idp_node published online; the estimates against the node's
    assert max_difference(joint_series(recorded, "/idp/torques"), joint_series(out, "/idp/torques")) <= 1e-9
    for topic in ("/observer/disturbance", "/observer/diagnosis"):
        assert max_difference(joint_series(recorded, topic), joint_series(out, topic)) <= 1e-9, topic


def test_replay_with_other_gains_gives_a_bag_the_report_reads(recorded, tmp_path, capsys):
    out = tmp_path / "k30"
    assert RP.main([str(recorded), "--out", str(out), "-p", "K:=30.0", "-p", "filter_tau:=0.0"]) == 0
    online = joint_series(recorded, "/observer/disturbance")
    tuned = joint_series(out, "/observer/disturbance")
    assert sorted(online) == sorted(tuned)
    diff = np.array([tuned[k][2] - online[k][2] for k in sorted(online)])
    assert np.max(np.abs(diff)) > 0.1        # N m: other gains, other estimates
    run = R.read_bag(str(out))
    st = R.observer_stats(run)
    assert st is not None and np.all(np.isfinite(st["nrms"]))
    R.write_report([str(out)], str(tmp_path / "report"))
    assert "## Observers" in (tmp_path / "report" / "README.md").read_text()
    # the configuration beside the bag; a plain replay of the replay starts from it and reproduces it
    params = yaml.safe_load((out / "inputs" / "observer_node.yaml").read_text())["observer_node"]["ros__parameters"]
    assert params["K"] == 30.0 and params["filter_tau"] == 0.0
    again = tmp_path / "k30_again"
    RP.replay(str(out), str(again))
    assert max_difference(tuned, joint_series(again, "/observer/disturbance")) <= 1e-9


@pytest.mark.parametrize("exclude, args, words", [
    (("/joint_states",), [], ["/joint_states"]),
    (("/idp/torques", "/reference_trajectory"), [], ["/idp/torques", "/reference_trajectory"]),
    ((), ["-p", "K:=-1.0"], ["K"]),
    ((), ["-p", "no_such_gain:=1.0"], ["no_such_gain"]),
    ((), ["-p", "K=3"], ["KEY:=VALUE"]),
])
def test_bad_input_is_exit_2_naming_it_and_nothing_written(recorded, tmp_path, capsys, exclude, args, words):
    bag = tmp_path / "in"
    copy_bag(str(recorded), str(bag), exclude=exclude)
    out = tmp_path / "out"
    assert RP.main([str(bag), "--out", str(out)] + args) == 2
    err = capsys.readouterr().err
    assert all(w in err for w in words), err
    assert "nothing written" in err and not os.path.exists(out)


def test_existing_output_is_refused(recorded, tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep").write_text("x")
    assert RP.main([str(recorded), "--out", str(out)]) == 2
    assert "exists" in capsys.readouterr().err and (out / "keep").read_text() == "x"


def test_report_without_ground_truth_agrees_with_the_ground_truth(recorded, tmp_path):
    bare = tmp_path / "real_drives"
    copy_bag(str(recorded), str(bare), exclude=("/sim/ground_truth",))
    truth, fk = R.read_bag(str(recorded)), R.read_bag(str(bare))
    assert truth.tool_source == "ground_truth" and fk.tool_source == "forward_kinematics"
    np.testing.assert_allclose(fk.t, truth.t, atol=1e-12)
    # noiseless lockstep: Pinocchio's FK of the measured q is the simulator's true tool point
    assert np.max(np.abs(fk.tool - truth.tool)) <= 1e-9
    assert np.max(np.abs(fk.error() - truth.error())) <= 1e-9
    assert R.observer_stats(fk) is None                   # nothing to score the estimate against
    est = R.estimate_stats(fk)
    # the estimate shown alone: its RMS is the recorded estimate's (computed here directly)
    th, dh = truth.d_hat
    np.testing.assert_allclose(est["rms"], np.sqrt(np.mean(dh[th >= R.OBS_SKIP] ** 2, axis=0)), rtol=1e-12)
    R.write_report([str(bare)], str(tmp_path / "report"))
    text = (tmp_path / "report" / "README.md").read_text()
    assert "## Observers without ground truth" in text and "NRMS error |" not in text
    assert "forward_kinematics" in text and (tmp_path / "report" / "observer_circle.png").is_file()
