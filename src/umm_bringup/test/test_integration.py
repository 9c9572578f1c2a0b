"""The whole system: in one process (all nodes, one executor, 0.5 s of the circle per mode),
through the launcher in separate processes (short circle, bag checked), and with a node killed
mid-run. The tool error is measured against the analytic circle (paper eq. 25), not against
anything the code computed."""
import os
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap_ros2.reader import read_ros2_messages
from rosbags.highlevel import AnyReader

from umm_bringup import launcher
from umm_common.config import ConfigError
from umm_bringup.inprocess import run_in_process, short_scenario

from launch_helpers import processes_in_domain  # noqa: E402

ROOT = Path(__file__).resolve().parents[3]
CIRCLE = str(ROOT / "config/scenarios/paper_circle.yaml")
DT = 0.001
# max tool error over 0.25 s <= t <= 0.5 s of the circle; the paper's circle maxima are 24 / 12 / 3 mm
# after transients (pid / acd / acd_observer); 0.5 s is still inside the observers' transient
BOUNDS_MM = {"pid": 24.0, "acd": 12.0, "acd_observer": 6.0, "acd_observer_ff": 2.0}
STAMPED = ("/joint_states", "/idp/torques", "/observer/disturbance", "/observer/residual")


def circle(t):
    return np.column_stack([0.3 * np.sin(1.5 * t) + 0.4, 0.3 * np.cos(1.5 * t) + 0.4, np.full_like(t, 0.01)])


def bag_messages(bag_dir):
    out = {}
    for f in sorted(Path(bag_dir).glob("*.mcap")):
        for m in read_ros2_messages(str(f)):
            out.setdefault(m.channel.topic, []).append(m.ros_msg)
    return out


def check_every_step_once(msgs, steps):
    """Each per-step topic holds every state 0..steps exactly once: nothing lost, nothing twice
    (sim_node waits for its last samples to be acknowledged before it exits)."""
    want = list(range(steps + 1))
    for topic in STAMPED:
        ks = sorted(round((m.header.stamp.sec + m.header.stamp.nanosec * 1e-9) / DT) for m in msgs[topic])
        assert ks == want, f"{topic}: {len(ks)} messages, expected states 0..{steps} once each"
    gt = sorted(round(m.data[0] / DT) for m in msgs["/sim/ground_truth"])
    assert gt == want
    # one command per state (the type has no stamp)
    assert len(msgs["/drive_commands"]) == steps + 1
    assert len(msgs["/reference_trajectory"]) == 1 and len(msgs["/reference_path"]) == 1


def tool_error_mm(msgs):
    gt = np.array([m.data for m in msgs["/sim/ground_truth"]])
    labels = msgs["/sim/ground_truth"][0].layout.dim[0].label.split(",")
    t = gt[:, labels.index("t")]
    tool = gt[:, [labels.index("tool_x"), labels.index("tool_y"), labels.index("tool_z")]]
    return t, 1e3 * np.linalg.norm(tool - circle(t), axis=1)


@pytest.fixture(scope="module")
def short_circle(tmp_path_factory):
    return short_scenario(CIRCLE, 0.5, str(tmp_path_factory.mktemp("scenarios")))


@pytest.mark.parametrize("mode", list(BOUNDS_MM))
def test_in_process_closed_loop(tmp_path, short_circle, mode):
    seen = {}

    def keep(nodes):
        seen.update({n: getattr(node, "published", None) for n, node in nodes.items()})
        seen["steps"] = nodes["sim_node"].sim.steps

    bag = tmp_path / f"circle_{mode}"
    res = run_in_process(short_circle, mode, run_dir=str(bag), executor="events", domain_id=41, keep=keep)
    steps = seen["steps"]
    assert steps == 500
    msgs = bag_messages(bag)
    check_every_step_once(msgs, steps)
    # the recorder's counts are the bag's, and equal what the publishing nodes counted
    for topic, n in res.counts.items():
        assert len(msgs.get(topic, [])) == n
    if seen.get("idp_node") is not None:
        assert seen["idp_node"] == len(msgs["/idp/torques"])
    if seen.get("controller_node") is not None:
        assert seen["controller_node"] == len(msgs["/drive_commands"])
    t, e = tool_error_mm(msgs)
    assert np.max(e[t >= 0.25]) <= BOUNDS_MM[mode], f"{mode}: max tool error {np.max(e[t >= 0.25]):.2f} mm"
    assert np.all(np.isfinite(e))


@pytest.fixture(scope="module")
def separate_run(tmp_path_factory):
    """0.3 s of the circle in acd_observer through the launcher, separate processes."""
    tmp = tmp_path_factory.mktemp("e2e")
    sc = short_scenario(CIRCLE, 0.3, str(tmp / "sc"))
    res = launcher.run(sc, "acd_observer", run_name="e2e", bags_dir=str(tmp / "bags"), domain_id=42,
                       progress=False)
    return sc, res


def test_launcher_end_to_end(separate_run):
    """Separate processes through the launcher (each node's own entry point, ros2 run
    semantics), recorded; the bag and the run record checked."""
    sc, res = separate_run
    bag = Path(res.bag)
    assert set(res.exit_codes) == {"recorder_node", "reference_node", "idp_node", "observer_node",
                                   "controller_node", "sim_node"}
    assert all(rc == 0 for rc in res.exit_codes.values()), res.exit_codes
    msgs = bag_messages(bag)
    check_every_step_once(msgs, 300)
    # /clock every clock_period (10 ms = 10 states) and at the last state: states 0, 10, ..., 300
    clock_ns = [m.clock.sec * 1_000_000_000 + m.clock.nanosec for m in msgs["/clock"]]
    assert clock_ns == [k * 10_000_000 for k in range(31)]
    assert "clock=31" in res.sim_summary.split() and res.warnings == []
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    counts = {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]}
    assert counts == {t: len(v) for t, v in msgs.items()} | {t: 0 for t in counts if t not in msgs}
    with AnyReader([bag]) as r:
        assert r.message_count == info["message_count"]
    # traceable: the inputs, one log per node, the launch record with the connected graph
    for f in ("paper_arm.urdf", "paper_drives.yaml", os.path.basename(sc), "sim_node.yaml", "controller_node.yaml"):
        assert (bag / "inputs" / f).is_file()
    for n in res.exit_codes:
        assert (bag / "logs" / f"{n}.log").stat().st_size > 0
    record = yaml.safe_load((bag / "launch.yaml").read_text())
    assert record["graph"]["/drive_commands"]["publishers"] == ["controller_node"]
    assert "mode:=acd_observer" in record["commands"]["controller_node"]
    assert not processes_in_domain(42)


def test_lockstep_composed_is_separate_processes_bit_for_bit(separate_run, tmp_path):
    """Lockstep is deterministic whatever the deployment: the same run composed (one process,
    intra-process delivery) records every per-step topic with the same content, message by
    message, as in separate processes (the experiment's lockstep runs rely on it). Failed when
    the composed simulator computed a state's ground truth after its /joint_states publish had
    run the chain: the first truth was a later state's."""
    from umm_bringup.report import PER_STEP, compare_bags
    sc, res = separate_run
    comp = launcher.run(sc, "acd_observer", run_name="composed", bags_dir=str(tmp_path), domain_id=43,
                        progress=False, composed=True)
    assert all(rc == 0 for rc in comp.exit_codes.values()), comp.exit_codes
    got = compare_bags(res.bag, comp.bag)
    assert got == {t: (301, 301, None) for t in PER_STEP}, got


def test_lockstep_stack_composed_with_the_simulator_apart_is_separate_processes_bit_for_bit(separate_run, tmp_path):
    """The drives apart (sim_node its own process), every other node composed: the state is
    taken once by the container and handed to idp, observer and controller by call (the
    fan-out), so the graph shows one /joint_states subscription of the container besides the
    recorder's own, and every per-step topic is the same, message by message, as with every node
    in its own process."""
    from umm_bringup.report import PER_STEP, compare_bags, launch_record
    sc, res = separate_run
    stack = "recorder_node,reference_node,idp_node,observer_node,controller_node"
    part = launcher.run(sc, "acd_observer", run_name="stack", bags_dir=str(tmp_path), domain_id=43,
                        progress=False, composed=stack)
    assert all(rc == 0 for rc in part.exit_codes.values()), part.exit_codes
    assert set(part.exit_codes) == {"sim_node", "composed"}
    assert part.graph["/joint_states"]["subscribers"] == ["controller_node", "recorder_node"], part.graph
    assert launch_record(part.bag)["deployment"] == "composed stack, simulator apart"
    got = compare_bags(res.bag, part.bag)
    assert got == {t: (301, 301, None) for t in PER_STEP}, got
    with pytest.raises(ConfigError, match="--compose idp_node,nobody: not nodes of this run: nobody"):
        launcher.run(sc, "acd_observer", run_name="bad", bags_dir=str(tmp_path), progress=False,
                     composed="idp_node,nobody")
    with pytest.raises(ConfigError, match="--compose sim_node,idp_node: sim_node is composed with every node"):
        launcher.run(sc, "acd_observer", run_name="bad", bags_dir=str(tmp_path), progress=False,
                     composed="sim_node,idp_node")
    assert not (tmp_path / "bad").exists()




def test_node_killed_mid_run(tmp_path):
    """SIGKILL the observer while the loop runs: the launcher names it, shows its log, stops the
    rest; the bag is finished and readable; nothing is left running."""
    sc = short_scenario(CIRCLE, 2.0, str(tmp_path / "sc"))
    bags = tmp_path / "bags"
    killed = {}

    def killer():
        log = bags / "fault" / "logs" / "sim_node.log"
        t_end = time.monotonic() + 120
        while time.monotonic() < t_end:
            if log.exists() and "start: scenario" in log.read_text(errors="replace"):
                break
            time.sleep(0.05)
        time.sleep(0.5)
        for pid in processes_in_domain(43):
            try:
                cmd = open(f"/proc/{pid}/cmdline", "rb").read()
            except OSError:
                continue
            if b"__node:=observer_node" in cmd:
                os.kill(pid, signal.SIGKILL)
                killed["pid"] = pid

    th = threading.Thread(target=killer, daemon=True)
    th.start()
    with pytest.raises(launcher.LaunchError) as e:
        launcher.run(sc, "acd_observer", run_name="fault", bags_dir=str(bags), domain_id=43, progress=False)
    th.join(timeout=10)
    assert killed, "the observer was never found"
    err = e.value
    assert err.node == "observer_node" and "killed by SIGKILL" in str(err) and err.code == 1
    assert "observer_node" in err.tail and err.report().count("\n") >= 3
    bag = bags / "fault"
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    with AnyReader([bag]) as r:
        assert r.message_count == info["message_count"] > 0
    record = yaml.safe_load((bag / "launch.yaml").read_text())
    assert record["failed_node"] == "observer_node"
    assert not processes_in_domain(43)


def test_six_joint_arm_in_process(tmp_path):
    """The 6-DOF arm (config/arm6.*) with an unknown 1 kg payload: nothing in the system is
    tied to three joints. Tool error against the analytic first side of the square: a straight
    line with the minimum-jerk time scaling s = 10 r^3 - 15 r^4 + 6 r^5, r = t / T,
    T = 1.875 L / v_peak (the waypoint path of docs/controller.md)."""
    sc = short_scenario(str(ROOT / "config/scenarios/arm6_square.yaml"), 1.0, str(tmp_path / "sc"))
    bag = tmp_path / "arm6"
    run_in_process(sc, "acd_observer_ff", run_dir=str(bag), executor="events", domain_id=43)
    msgs = bag_messages(bag)
    check_every_step_once(msgs, 1000)
    assert len(msgs["/joint_states"][0].name) == 6 and len(msgs["/drive_commands"][0].data) == 6
    pts = yaml.safe_load(open(sc))["path"]["points"]
    p0, p1 = np.array(pts[0]), np.array(pts[1])
    T = 1.875 * np.linalg.norm(p1 - p0) / 0.2
    gt = np.array([m.data for m in msgs["/sim/ground_truth"]])
    labels = msgs["/sim/ground_truth"][0].layout.dim[0].label.split(",")
    t = gt[:, labels.index("t")]
    tool = gt[:, [labels.index("tool_x"), labels.index("tool_y"), labels.index("tool_z")]]
    r = np.clip(t / T, 0.0, 1.0)[:, None]
    ref = p0 + (p1 - p0) * (10 * r ** 3 - 15 * r ** 4 + 6 * r ** 5)
    err_mm = 1e3 * np.linalg.norm(tool - ref, axis=1)
    assert np.max(err_mm[t >= 0.25]) < 3.0, f"max tool error {np.max(err_mm[t >= 0.25]):.2f} mm"
