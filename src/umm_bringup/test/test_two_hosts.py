"""Two hosts: the simulated drives in one Linux network namespace, the rest of the stack in
another, joined by a veth pair, DDS discovery over that link only (SUBNET range plus static
peers), the loop closed in real time across it (issue 8).

Host A (10.77.0.1): sim_node, mode realtime. Host B (10.77.0.2): reference, idp, observer and
controller composed in one process (composed_nodes, timing realtime) and the recorder. The
check is functional, not timed: the arm follows the circle (a loop that did not close across
the link drifts by hundreds of mm), every state of the run was published, no command timeout.
Needs root and `ip netns`; skipped with the reason where namespaces cannot be made.
"""
import os
import shutil
import signal
import subprocess
import sys
import uuid

import numpy as np
import pytest

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..", ".."))
PERIOD = 0.004          # 250 Hz: the rate separate processes hold on 2 cores (docs/performance.md)
DURATION = 1.5


def _sh(*cmd, check=True):
    return subprocess.run(list(cmd), capture_output=True, text=True, check=check)


@pytest.fixture
def namespaces():
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.skip("needs root and iproute2 (ip netns) to make two network namespaces")
    tag = uuid.uuid4().hex[:6]
    a, b, va, vb = f"umm_a_{tag}", f"umm_b_{tag}", f"uva{tag}", f"uvb{tag}"
    try:
        _sh("ip", "netns", "add", a)
        _sh("ip", "netns", "add", b)
    except subprocess.CalledProcessError as exc:
        _sh("ip", "netns", "del", a, check=False)
        pytest.skip(f"cannot create network namespaces here: {exc.stderr.strip()}")
    try:
        _sh("ip", "link", "add", va, "type", "veth", "peer", "name", vb)
        _sh("ip", "link", "set", va, "netns", a)
        _sh("ip", "link", "set", vb, "netns", b)
        for ns, dev, addr in ((a, va, "10.77.0.1/24"), (b, vb, "10.77.0.2/24")):
            _sh("ip", "netns", "exec", ns, "ip", "addr", "add", addr, "dev", dev)
            _sh("ip", "netns", "exec", ns, "ip", "link", "set", "lo", "up")
            _sh("ip", "netns", "exec", ns, "ip", "link", "set", dev, "up", "multicast", "on")
            _sh("ip", "netns", "exec", ns, "ip", "route", "add", "224.0.0.0/4", "dev", dev)
        yield a, b
    finally:
        _sh("ip", "netns", "del", a, check=False)
        _sh("ip", "netns", "del", b, check=False)


def test_loop_closes_in_real_time_across_two_network_namespaces(namespaces, tmp_path):
    from mcap_ros2.reader import read_ros2_messages

    from umm_bringup import launcher
    from umm_bringup.composition import write_parameters
    from umm_bringup.registry import REALTIME_OVERRIDES
    sys.path.insert(0, os.path.join(ROOT, "scripts"))
    from experiment import realtime_scenario

    ns_a, ns_b = namespaces
    scenario = realtime_scenario(os.path.join(ROOT, "config/scenarios/paper_circle.yaml"), PERIOD, DURATION,
                                 str(tmp_path))
    bag = tmp_path / "two_hosts"
    specs, _sc = launcher.plan(scenario, "acd_observer_ff", str(bag), os.path.join(ROOT, "config/nodes"),
                               list(REALTIME_OVERRIDES))
    by = {s.name: s for s in specs}
    composed = ["reference_node", "idp_node", "observer_node", "controller_node"]
    # host B's container takes /joint_states once for its nodes (umm_bringup.composition's
    # fan-out): the simulator waits for that one and the recorder's
    by["sim_node"].overrides["expected_subscribers"] = launcher.expected_joint_state_subscribers(
        [s.name for s in specs], composed)
    sim_params = write_parameters([by["sim_node"]], str(tmp_path / "host_a.yaml"))
    b_params = write_parameters([by[n] for n in composed], str(tmp_path / "host_b.yaml"))
    rec_params = write_parameters([by["recorder_node"]], str(tmp_path / "recorder.yaml"))
    env = dict(os.environ, ROS_DOMAIN_ID="64", ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET")
    env.pop("ROS_LOCALHOST_ONLY", None)
    py = sys.executable
    logs = {k: open(tmp_path / f"{k}.log", "w") for k in ("a", "b", "rec")}
    procs = []
    try:
        def start(ns, peer, argv, log):
            e = dict(env, ROS_STATIC_PEERS=peer)
            p = subprocess.Popen(["ip", "netns", "exec", ns, "env", *[f"{k}={v}" for k, v in e.items()
                                                                       if k.startswith(("ROS_", "RMW_"))],
                                  *argv], env=e, stdout=log, stderr=subprocess.STDOUT, cwd=ROOT)
            procs.append(p)
            return p

        rec = start(ns_b, "10.77.0.1", [py, "-m", "umm_bringup.recorder_node", "--ros-args", "--params-file",
                                         rec_params], logs["rec"])
        host_b = start(ns_b, "10.77.0.1", [py, "-m", "umm_bringup.composition", "--nodes", ",".join(composed),
                                            "--ros-args", "--params-file", b_params], logs["b"])
        host_a = start(ns_a, "10.77.0.2", [py, "-m", "umm_sim.sim_node", "--ros-args", "--params-file",
                                            sim_params], logs["a"])
        rc = host_a.wait(timeout=180)
        for p in (host_b, rec):
            p.send_signal(signal.SIGINT)
        for p in (host_b, rec):
            p.wait(timeout=60)
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
        for f in logs.values():
            f.close()
    out_a = (tmp_path / "a.log").read_text()
    assert rc == 0, out_a[-3000:]
    summary = next(ln for ln in out_a.splitlines() if ln.startswith("sim_node:"))
    print(summary)
    assert " done: " in summary and "timeouts=0" in summary and "rejected=0" in summary, summary
    rows, labels = [], None
    for f in sorted(bag.glob("*.mcap")):
        for m in read_ros2_messages(str(f), topics=["/sim/ground_truth"]):
            labels = labels or m.ros_msg.layout.dim[0].label.split(",")
            rows.append(list(m.ros_msg.data))
    assert rows, (tmp_path / "rec.log").read_text()[-2000:]
    gt = np.array(rows)
    t = gt[:, labels.index("t")]
    tool = gt[:, [labels.index(k) for k in ("tool_x", "tool_y", "tool_z")]]
    ref = np.column_stack([0.3 * np.sin(1.5 * t) + 0.4, 0.3 * np.cos(1.5 * t) + 0.4, np.full_like(t, 0.01)])
    err_mm = 1e3 * np.linalg.norm(tool - ref, axis=1)[t >= 0.5]
    assert t[-1] == pytest.approx(DURATION)                # the whole run, on the plant's clock
    print(f"two hosts: max tool error {np.max(err_mm):.2f} mm, RMS {np.sqrt(np.mean(err_mm ** 2)):.2f} mm")
    # measured 3-6 mm; 60 mm leaves room for a loaded machine, an open loop drifts by 100s of mm
    assert err_mm.size > 0 and np.max(err_mm) < 60.0, f"max tool error {np.max(err_mm):.1f} mm"
