"""The launcher never harms what is around a run and refuses a run it cannot do before it
starts anything: run names are plain folder names, --overwrite deletes only a previous run's
folder, --domain is a valid ROS domain id, the run's files agree with each other (arm, hydro,
drives, events, sim_node's internal_step), and it relies on the recorder's own idle signal,
not on CPU ticks. A killed recorder is reported with the way to recover the bag."""
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml

from umm_bringup import launcher, plan as planmod
from umm_common.config import ConfigError

from launch_helpers import processes_in_domain  # noqa: E402

ROOT = Path(__file__).resolve().parents[3]
CIRCLE = ROOT / "config/scenarios/paper_circle.yaml"




def cli(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "umm_bringup.launcher", *map(str, args)],
                          capture_output=True, text=True, timeout=120, cwd=cwd)


def scenario_with(tmp_path, name="user.yaml", **changes):
    data = yaml.safe_load(CIRCLE.read_text())
    for key in ("urdf", "hydro"):
        data["arm"][key] = str(ROOT / data["arm"][key])
    data["drives"] = str(ROOT / data["drives"])
    for k, v in changes.items():
        if k in ("urdf", "hydro"):
            data["arm"][k] = str(v)
        else:
            data[k] = v
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data))
    return p


# ------------------------------------------------------------------ 5: run names, --overwrite
@pytest.mark.parametrize("name", ["..", ".", "", "a/b", "../x", "/tmp/x", ".hidden", "x/..", " x"])
def test_run_name_must_be_a_plain_folder_name(tmp_path, no_start, name):
    bags = tmp_path / "bags"
    bags.mkdir()
    (bags / "keep.txt").write_text("precious")
    with pytest.raises(ConfigError) as e:
        launcher.run(str(CIRCLE), "pid", run_name=name, bags_dir=str(bags), overwrite=True, progress=False)
    assert str(e.value).startswith("command line: --run: ")
    assert sorted(os.listdir(bags)) == ["keep.txt"] and (bags / "keep.txt").read_text() == "precious"


def test_run_dotdot_overwrite_does_not_delete_the_parent(tmp_path):
    """The defect: --run .. --overwrite removed the whole parent of --bags (the repository)."""
    parent = tmp_path / "repo"
    (parent / "bags").mkdir(parents=True)
    (parent / "README.md").write_text("the repository")
    (parent / "bags" / "old_run").mkdir()
    r = cli(CIRCLE, "--mode", "pid", "--run", "..", "--overwrite", "--bags", parent / "bags")
    assert r.returncode == launcher.EXIT_CONFIG, r.stderr
    assert "--run" in r.stderr and "nothing started" in r.stderr
    assert (parent / "README.md").read_text() == "the repository" and (parent / "bags" / "old_run").is_dir()


def test_overwrite_refuses_a_folder_that_is_not_a_previous_run(tmp_path, no_start):
    bags = tmp_path / "bags"
    (bags / "mine").mkdir(parents=True)
    (bags / "mine" / "thesis.tex").write_text("years of work")
    with pytest.raises(launcher.LaunchError) as e:
        launcher.run(str(CIRCLE), "pid", run_name="mine", bags_dir=str(bags), overwrite=True, progress=False)
    assert e.value.code == launcher.EXIT_CONFIG
    assert "does not look like a previous run" in str(e.value) and "nothing deleted" in str(e.value)
    assert (bags / "mine" / "thesis.tex").read_text() == "years of work"


def test_overwrite_refuses_a_symbolic_link(tmp_path, no_start):
    bags = tmp_path / "bags"
    bags.mkdir()
    target = tmp_path / "elsewhere"
    target.mkdir()
    (target / "metadata.yaml").write_text("x")           # looks like a run, but is not in bags/
    os.symlink(target, bags / "link")
    with pytest.raises(launcher.LaunchError, match="symbolic link"):
        launcher.run(str(CIRCLE), "pid", run_name="link", bags_dir=str(bags), overwrite=True, progress=False)
    assert (target / "metadata.yaml").read_text() == "x" and os.path.islink(bags / "link")


def test_without_overwrite_an_existing_run_is_refused(tmp_path, no_start):
    bags = tmp_path / "bags"
    (bags / "r").mkdir(parents=True)
    (bags / "r" / "metadata.yaml").write_text("x")
    with pytest.raises(launcher.LaunchError, match="exists") as e:
        launcher.run(str(CIRCLE), "pid", run_name="r", bags_dir=str(bags), progress=False)
    assert e.value.code == launcher.EXIT_CONFIG and (bags / "r" / "metadata.yaml").exists()


@pytest.mark.parametrize("marker", ["metadata.yaml", "r_0.mcap", "logs/"])
def test_overwrite_replaces_a_previous_run_only(tmp_path, no_start, marker):
    bags = tmp_path / "bags"
    run_dir = bags / "r"
    run_dir.mkdir(parents=True)
    (bags / "other_run").mkdir()
    (bags / "sibling.txt").write_text("stays")
    if marker.endswith("/"):
        (run_dir / marker).mkdir()
    else:
        (run_dir / marker).write_text("old")
    (run_dir / "launch.yaml").write_text("old")
    with pytest.raises(AssertionError, match="a process was started"):   # got as far as starting
        launcher.run(str(CIRCLE), "pid", run_name="r", bags_dir=str(bags), overwrite=True, progress=False)
    assert sorted(os.listdir(run_dir)) == ["logs"]          # the old run is gone, the new one begun
    assert (bags / "sibling.txt").read_text() == "stays" and (bags / "other_run").is_dir()


# ------------------------------------------------------------------ 12: --domain
@pytest.mark.parametrize("domain", ["300", "-1", "102", "233"])
def test_invalid_domain_is_refused_before_anything_exists(tmp_path, domain):
    bags = tmp_path / "bags"
    r = cli(CIRCLE, "--mode", "pid", "--run", "d", "--bags", bags, "--domain", domain)
    assert r.returncode == launcher.EXIT_CONFIG, r.stderr
    line = r.stderr.strip()
    assert "Traceback" not in r.stderr and len(line.splitlines()) == 1
    assert line.startswith("launch_experiment: command line: --domain: must be 0..101, got ")
    assert "ephemeral port range" in line and "232" in line and line.endswith("(nothing started)")
    assert not bags.exists()


def test_domain_range_api(tmp_path, no_start):
    for d in (0, 101):
        assert planmod.check_domain(d) == d
    for d in (-1, 102, 300, True, "7"):
        with pytest.raises(ConfigError, match="--domain"):
            planmod.check_domain(d)
    with pytest.raises(ConfigError, match="--domain"):
        launcher.run(str(CIRCLE), "pid", bags_dir=str(tmp_path / "bags"), domain_id=300, progress=False)
    assert not (tmp_path / "bags").exists()


# ------------------------------------------------------------------ 9: the files against each other
def _renamed_joint_urdf(tmp_path):
    text = (ROOT / "config/paper_arm.urdf").read_text().replace('joint name="joint3"', 'joint name="elbow"')
    p = tmp_path / "renamed.urdf"
    p.write_text(text)
    return p


def _hydro_with_extra_link(tmp_path):
    data = yaml.safe_load((ROOT / "config/paper_arm_hydro.yaml").read_text())
    data["links"]["link9"] = data["links"]["link3"]
    p = tmp_path / "hydro.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def _drives_without_J(tmp_path):
    data = yaml.safe_load((ROOT / "config/paper_drives.yaml").read_text())
    del data["defaults"]["J"]
    p = tmp_path / "drives.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


@pytest.mark.parametrize("case", ["urdf_joints_vs_drives", "hydro_links_vs_urdf", "drive_parameter_missing",
                                  "event_unknown_joint", "internal_step_scenario", "internal_step_override"])
def test_cross_file_errors_are_found_before_anything_starts(tmp_path, no_start, case):
    extra = []
    if case == "urdf_joints_vs_drives":
        sc = scenario_with(tmp_path, urdf=_renamed_joint_urdf(tmp_path))
        file, fld, text = ROOT / "config/paper_drives.yaml", "joints.elbow", "missing: the arm has this joint"
    elif case == "hydro_links_vs_urdf":
        hydro = _hydro_with_extra_link(tmp_path)
        sc = scenario_with(tmp_path, hydro=hydro)
        file, fld, text = hydro, "links.link9", "no link of this name"
    elif case == "drive_parameter_missing":
        drives = _drives_without_J(tmp_path)
        sc = scenario_with(tmp_path, drives=str(drives))
        file, fld, text = drives, "joints.joint1.J", "missing (and no defaults.J)"
    elif case == "event_unknown_joint":
        sc = scenario_with(tmp_path, events=[{"time": 1.0, "joints": ["joint1"], "scale": {"kv": 1.2}},
                                             {"time": 2.0, "joints": ["joint7"], "scale": {"kv": 1.2}}])
        file, fld, text = sc, "events[1].joints", "unknown joint 'joint7'"
    elif case == "internal_step_scenario":
        sc = scenario_with(tmp_path, control_period=0.00105)          # 4.2 s = 4000 periods; 1e-4 s does not divide it
        file, fld, text = (ROOT / "config/nodes/sim_node.yaml", "sim_node.ros__parameters.internal_step",
                           "does not divide")
    else:
        sc = CIRCLE
        extra = ["sim_node:internal_step:=0.0003"]
        file, fld, text = (ROOT / "config/nodes/sim_node.yaml", "sim_node.ros__parameters.internal_step",
                           "does not divide")
    bags = tmp_path / "bags"
    with pytest.raises(ConfigError) as e:
        launcher.run(str(sc), "acd_observer", run_name="x", bags_dir=str(bags), extra=extra, progress=False)
    msg = str(e.value)
    assert msg.startswith(f"{file}: {fld}: ") and text in msg, msg
    assert not bags.exists()


def test_plant_arm_of_sim_node_must_have_the_arms_joints(tmp_path, no_start):
    urdf = _renamed_joint_urdf(tmp_path)
    with pytest.raises(ConfigError) as e:
        launcher.plan(str(CIRCLE), "pid", str(tmp_path / "r"),
                      extra=[f"sim_node:arm_urdf:={urdf}",
                             f"sim_node:arm_hydro:={ROOT / 'config/paper_arm_hydro.yaml'}"])
    assert str(e.value).startswith(f"{ROOT / 'config/nodes/sim_node.yaml'}: sim_node.ros__parameters.arm_urdf: ")
    assert "must be the same" in str(e.value)


def test_cross_file_error_on_the_command_line_exits_2_and_leaves_no_folder(tmp_path):
    sc = scenario_with(tmp_path, events=[{"time": 1.0, "joints": ["wrist"], "scale": {"Mfr": 1.5}}])
    bags = tmp_path / "bags"
    r = cli(sc, "--mode", "pid", "--run", "c", "--bags", bags)
    assert r.returncode == launcher.EXIT_CONFIG
    assert r.stderr.strip() == (f"launch_experiment: {sc}: events[0].joints: unknown joint 'wrist': the arm "
                                f"({ROOT / 'config/paper_arm.urdf'}) has joint1, joint2, joint3 (nothing started)")
    assert not bags.exists()


# ------------------------------------------------------------------ 10: missing files name their parameter
def test_missing_urdf_in_the_scenario_names_scenario_and_field(tmp_path, no_start):
    sc = scenario_with(tmp_path, urdf=tmp_path / "nope.urdf")
    with pytest.raises(ConfigError) as e:
        launcher.run(str(sc), "pid", bags_dir=str(tmp_path / "bags"), progress=False)
    assert str(e.value) == f"{sc}: arm.urdf: file not found: {tmp_path / 'nope.urdf'}"


def test_missing_urdf_of_a_node_parameter_names_file_and_parameter(tmp_path, no_start):
    missing = tmp_path / "nope.urdf"
    with pytest.raises(ConfigError) as e:
        launcher.run(str(CIRCLE), "pid", bags_dir=str(tmp_path / "bags"), progress=False,
                     extra=[f"sim_node:arm_urdf:={missing}",
                            f"sim_node:arm_hydro:={ROOT / 'config/paper_arm_hydro.yaml'}"])
    assert str(e.value) == (f"{ROOT / 'config/nodes/sim_node.yaml'}: sim_node.ros__parameters.arm_urdf: "
                            f"file not found: {missing}")
    assert not (tmp_path / "bags").exists()


# ------------------------------------------------------------------ 11: no CPU-tick heuristic
def test_no_cpu_tick_heuristic_the_recorders_idle_signal_instead():
    import umm_bringup.launcher as L
    import umm_bringup.progress as P
    import umm_bringup.supervise as S
    for mod in (L, P, S, planmod):
        src = Path(mod.__file__).read_text()
        assert "/proc" not in src and "SC_CLK_TCK" not in src and "utime" not in src, mod.__name__
    assert not hasattr(L, "wait_idle") and not hasattr(L, "_group_cpu_ticks")
    assert hasattr(P.GraphWatcher, "wait_recorder_idle")


class _FakeWatcher:
    """GraphWatcher.wait_recorder_idle on scripted recorder statuses."""
    wait_recorder_idle = launcher.GraphWatcher.wait_recorder_idle
    recorder_status = launcher.GraphWatcher.recorder_status

    def __init__(self, script):
        self.script = script        # [(at s after start, idle)]
        self._recorder = []
        self.t0 = time.monotonic()

    def spin_some(self):
        now = time.monotonic() - self.t0
        while self.script and self.script[0][0] <= now:
            _at, idle = self.script.pop(0)
            self._recorder.append((time.monotonic(), {"idle": "true" if idle else "false"}, b"\x00", ""))


def test_launcher_waits_for_the_recorders_idle_status():
    w = _FakeWatcher([(0.0, False), (0.4, True)])
    t = time.monotonic()
    assert w.wait_recorder_idle(t, 5.0)
    assert 0.35 <= time.monotonic() - t < 2.0
    w = _FakeWatcher([(0.0, True), (0.05, False)])      # idle, then busy again: not idle
    assert not w.wait_recorder_idle(time.monotonic(), 0.6)


# ------------------------------------------------------------------ 13: the launcher warns about loss
def test_launcher_warns_about_messages_the_recorder_lost(tmp_path):
    from umm_bringup.bag import BagWriter, qos_profile
    d = tmp_path / "lossy"
    with BagWriter(str(d)) as b:
        b.add_topic("/clock", "rosgraph_msgs/msg/Clock", [qos_profile(depth=1, reliability="best_effort")])
        b.close(custom_data={"umm.lost_messages": "4", "umm.lost_by_topic": '{"/clock": 4}'})
    assert launcher.bag_losses(str(d)) == {"/clock": 4}
    lines = launcher.loss_warnings(str(d), 0)
    assert lines[0].startswith("recorder_node lost 4 messages: /clock 4")
    assert any("/joint_states" in ln for ln in lines)       # and the per-step counts are short


# ------------------------------------------------------------------ 14: killed recorder: say how to recover


def test_recorder_killed_mid_run_is_reported_with_the_recovery(tmp_path):
    from rosbags.highlevel import AnyReader
    from umm_bringup.inprocess import short_scenario
    from umm_bringup.reindex import reindex

    sc = short_scenario(str(CIRCLE), 2.0, str(tmp_path / "sc"))
    bags = tmp_path / "bags"
    domain = 44
    killed = {}

    def killer():
        # once the first 768 KiB chunk is on disk (the chunk being filled dies with the recorder)
        mcap = bags / "rk" / "rk_0.mcap"
        t_end = time.monotonic() + 120
        while time.monotonic() < t_end:
            if mcap.exists() and mcap.stat().st_size > 900_000:
                break
            time.sleep(0.05)
        for pid in processes_in_domain(domain):
            try:
                cmd = open(f"/proc/{pid}/cmdline", "rb").read()
            except OSError:
                continue
            if b"__node:=recorder_node" in cmd:
                os.kill(pid, signal.SIGKILL)
                killed["pid"] = pid

    th = threading.Thread(target=killer, daemon=True)
    th.start()
    with pytest.raises(launcher.LaunchError) as e:
        launcher.run(sc, "pid", run_name="rk", bags_dir=str(bags), domain_id=domain, progress=False)
    th.join(timeout=10)
    assert killed, "the recorder was never found"
    msg = str(e.value)
    assert e.value.node == "recorder_node" and "killed by SIGKILL" in msg
    assert f"reindex_bag {bags / 'rk'}" in msg and "python -m umm_bringup.reindex" in msg
    assert not (bags / "rk" / "metadata.yaml").exists()
    assert not processes_in_domain(domain)
    info = reindex(str(bags / "rk"))
    with AnyReader([bags / "rk"]) as r:
        assert r.message_count == info["message_count"] > 0
