"""The launcher validates everything before it starts anything: a bad scenario or parameter
file gives one clear '<file>: <field>: <what>' line and no process, no bag directory."""
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from umm_bringup import launcher
from umm_common.config import ConfigError

ROOT = Path(__file__).resolve().parents[3]
CIRCLE = ROOT / "config/scenarios/paper_circle.yaml"




def scenario_with(tmp_path, **changes):
    data = yaml.safe_load(CIRCLE.read_text())
    for k, v in changes.items():
        data[k] = v
    for key in ("urdf", "hydro"):
        data["arm"][key] = str(ROOT / data["arm"][key])
    data["drives"] = str(ROOT / data["drives"])
    p = tmp_path / "user.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def config_with(tmp_path, node, key, value):
    d = tmp_path / "nodes"
    shutil.copytree(ROOT / "config/nodes", d)
    f = d / f"{node}.yaml"
    data = yaml.safe_load(f.read_text())
    data[node]["ros__parameters"][key] = value
    f.write_text(yaml.safe_dump(data))
    return d, f


@pytest.mark.parametrize("changes, field, text", [
    ({"duration": -1.0}, "duration", "must be > 0"),
    ({"durration": 4.0}, "durration", "unknown key"),
    ({"control_period": 0.0017}, "duration", "whole number of control periods"),
])
def test_bad_scenario(tmp_path, no_start, changes, field, text):
    p = scenario_with(tmp_path, **changes)
    with pytest.raises(ConfigError) as e:
        launcher.run(str(p), "pid", bags_dir=str(tmp_path / "bags"), progress=False)
    assert str(e.value).startswith(f"{p}: {field}: ") and text in str(e.value)
    assert not (tmp_path / "bags").exists()


def test_missing_scenario_file(tmp_path, no_start):
    with pytest.raises(ConfigError, match="file not found"):
        launcher.run(str(tmp_path / "nope.yaml"), "pid", bags_dir=str(tmp_path / "bags"), progress=False)


@pytest.mark.parametrize("node, key, value, text", [
    ("observer_node", "g_star", -5.0, "g_star"),
    ("controller_node", "kp", "high", "kp"),
    ("sim_node", "use_sim_time", True, "use_sim_time"),
    ("idp_node", "evalution", "measured", "unknown key"),
    ("recorder_node", "queue_depth", 0, "queue_depth"),
])
def test_bad_parameter_file(tmp_path, no_start, node, key, value, text):
    d, f = config_with(tmp_path, node, key, value)
    with pytest.raises(ConfigError) as e:
        launcher.run(str(CIRCLE), "acd", bags_dir=str(tmp_path / "bags"), config_dir=str(d), progress=False)
    msg = str(e.value)
    assert msg.startswith(f"{f}: ") and text in msg
    assert not (tmp_path / "bags").exists()


def test_controller_mode_from_the_command_line_is_checked(tmp_path, no_start):
    with pytest.raises(ConfigError, match="--mode"):
        launcher.run(str(CIRCLE), "fuzzy", bags_dir=str(tmp_path / "bags"), progress=False)
    with pytest.raises(ConfigError, match="NODE:KEY:=VALUE"):
        launcher.run(str(CIRCLE), "pid", bags_dir=str(tmp_path / "bags"), extra=["g_star=1"], progress=False)
    with pytest.raises(ConfigError, match="observer_node.ros__parameters.g_star"):
        launcher.run(str(CIRCLE), "pid", bags_dir=str(tmp_path / "bags"), extra=["observer_node:g_star:=-1.0"],
                     progress=False)


def test_a_package_missing_from_the_install_is_named(tmp_path, no_start, monkeypatch):
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p and "umm_sim" not in p]
    monkeypatch.setenv("AMENT_PREFIX_PATH", os.pathsep.join(prefixes) or str(tmp_path))
    monkeypatch.setenv("PATH", "/usr/bin:/bin")     # no ros2 command: the launcher's own lookup
    with pytest.raises(launcher.LaunchError) as e:
        launcher.run(str(CIRCLE), "pid", bags_dir=str(tmp_path / "bags"), progress=False)
    assert e.value.node == "sim_node" and "Package 'umm_sim' not found" in str(e.value)
    assert e.value.code == launcher.EXIT_CONFIG
    assert not (tmp_path / "bags").exists()


def test_command_line_is_launch_ros_style(tmp_path):
    specs, _sc = launcher.plan(str(CIRCLE), "acd_observer_ff", str(tmp_path / "run"))
    by = {s.name: s for s in specs}
    argv = launcher.command_line(by["controller_node"], use_ros2=True)
    assert argv[:4] == ["ros2", "run", "umm_controller", "controller_node"]
    assert argv[4:9] == ["--ros-args", "-r", "__node:=controller_node", "--params-file",
                         str(ROOT / "config/nodes/controller_node.yaml")]
    assert "mode:=acd_observer_ff" in argv
    sim = launcher.command_line(by["sim_node"], use_ros2=True)
    assert f"scenario:={CIRCLE}" in sim and "expected_subscribers:=4" in sim
    assert [s.name for s in specs][-1] == "sim_node" and specs[0].name == "recorder_node"


def test_cli_exit_code_and_message(tmp_path):
    p = scenario_with(tmp_path, duration="long")
    r = subprocess.run([sys.executable, "-m", "umm_bringup.launcher", str(p), "--bags", str(tmp_path / "bags")],
                       capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == launcher.EXIT_CONFIG
    assert r.stderr.strip() == f"launch_experiment: {p}: duration: must be a number, got 'long' (nothing started)"
    assert not (tmp_path / "bags").exists()


def test_missing_file_of_a_node_parameter_names_the_file_and_the_parameter(tmp_path, no_start):
    """Was '<path>: file not found' (from the URDF loader) once the node ran: now the parameter
    table's check names the parameter file and the parameter, before anything starts."""
    d, f = config_with(tmp_path, "idp_node", "arm_urdf", "config/no_such_arm.urdf")
    from umm_common.config import ros_parameters, resolve_path
    from umm_dynamics import idp_node
    missing = resolve_path("config/no_such_arm.urdf")
    with pytest.raises(ConfigError) as e:
        idp_node.validate_parameters(ros_parameters(str(f), "idp_node"))
    assert str(e.value) == f"{f}: idp_node.ros__parameters.arm_urdf: file not found: {missing}"
    # through the launcher, with the override on the command line
    with pytest.raises(ConfigError) as e:
        launcher.run(str(CIRCLE), "pid", bags_dir=str(tmp_path / "bags"), progress=False,
                     extra=["idp_node:arm_urdf:=config/no_such_arm.urdf"])
    assert str(e.value) == (f"{ROOT / 'config/nodes/idp_node.yaml'}: idp_node.ros__parameters.arm_urdf: "
                            f"file not found: {missing}")
    assert not (tmp_path / "bags").exists()


def test_missing_file_of_a_node_started_by_hand(tmp_path):
    from umm_bringup import ros2run
    _d, f = config_with(tmp_path, "idp_node", "arm_urdf", str(tmp_path / "gone.urdf"))
    r = subprocess.run([ros2run.executable_path("umm_dynamics", "idp_node"), "--ros-args", "--params-file", str(f)],
                       capture_output=True, text=True, timeout=120, env=dict(os.environ, ROS_DOMAIN_ID="45"))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert f"[ERROR] {f}: idp_node.ros__parameters.arm_urdf: file not found: {tmp_path / 'gone.urdf'}" in r.stderr


def test_the_realtime_dds_profile_is_named_where_jazzys_fast_dds_reads_it(tmp_path):
    """Jazzy's Fast DDS (2.14) reads FASTRTPS_DEFAULT_PROFILES_FILE only (3.x: FASTDDS_...): the
    shipped profile goes into both, and a profile the user names in either wins. The check
    that matters, that Fast DDS 2.14 applies it, is a process that publishes with a profile
    changing its heartbeat period: acknowledged at once where the default waits ~3 s."""
    import subprocess
    import sys
    import textwrap
    from umm_bringup import launcher
    env = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    path = launcher.dds_profile(env, realtime=True)
    assert path.endswith("config/fastdds_realtime_localhost.xml")
    assert env["FASTRTPS_DEFAULT_PROFILES_FILE"] == env["FASTDDS_DEFAULT_PROFILES_FILE"] == path
    own = {"FASTRTPS_DEFAULT_PROFILES_FILE": "/mine.xml"}
    assert launcher.dds_profile(own, realtime=True) == "/mine.xml" and "FASTDDS_DEFAULT_PROFILES_FILE" not in own
    lock = {}
    assert launcher.dds_profile(lock, realtime=False).endswith("config/fastdds_lockstep.xml")
    assert lock["FASTRTPS_DEFAULT_PROFILES_FILE"] == lock["FASTDDS_DEFAULT_PROFILES_FILE"]
    assert launcher.dds_profile(dict(own), realtime=False) == "/mine.xml"
    # the variable Jazzy's Fast DDS reads: a participant built with a profile whose writers send
    # heartbeats every 20 ms gets its one sample acknowledged by a subscriber in another process
    profile = tmp_path / "hb.xml"
    profile.write_text(textwrap.dedent("""\
        <?xml version="1.0" encoding="UTF-8" ?>
        <profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
          <data_writer profile_name="w" is_default_profile="true">
            <times><heartbeatPeriod><sec>0</sec><nanosec>20000000</nanosec></heartbeatPeriod></times>
          </data_writer>
        </profiles>
        """))
    code = textwrap.dedent("""
        import sys, time, rclpy
        from rclpy.duration import Duration
        from std_msgs.msg import String
        rclpy.init(domain_id=int(sys.argv[2]))
        n = rclpy.create_node(sys.argv[1])
        if sys.argv[1] == "sub":
            n.create_subscription(String, "/hb", lambda m: None, 10)
            end = time.monotonic() + 30
            while time.monotonic() < end:
                rclpy.spin_once(n, timeout_sec=0.1)
        else:
            p = n.create_publisher(String, "/hb", 10)
            while p.get_subscription_count() < 1:
                rclpy.spin_once(n, timeout_sec=0.1)
            time.sleep(0.5)
            acked = []
            for _ in range(3):
                p.publish(String(data="x"))
                acked.append(p.wait_for_all_acked(Duration(seconds=1, nanoseconds=500_000_000)))
                time.sleep(0.3)
            print(all(acked))
    """)
    results = {}
    for variable, domain in (("FASTRTPS_DEFAULT_PROFILES_FILE", 57), ("", 58)):
        run_env = {k: v for k, v in __import__("os").environ.items() if k not in launcher.DDS_PROFILE_VARIABLES}
        if variable:
            run_env[variable] = str(profile)
        sub = subprocess.Popen([sys.executable, "-c", code, "sub", str(domain)], env=run_env)
        try:
            out = subprocess.run([sys.executable, "-c", code, "pub", str(domain)], env=run_env, capture_output=True,
                                 text=True, timeout=60)
        finally:
            sub.kill()
            sub.wait()
        results[variable or "none"] = out.stdout.strip()
    # with the profile every sample is acknowledged within 1.5 s; with the defaults (a heartbeat
    # every 3 s) not every one
    assert results == {"FASTRTPS_DEFAULT_PROFILES_FILE": "True", "none": "False"}, results
