"""ros2 run without ros2cli: lookup, executable search, argument passing, texts and exit codes
as ros2run (ros2/ros2cli jazzy) has them (../shared/notes/ros2-compat.md)."""
import os
import signal
import stat
import subprocess
import sys

import pytest

from umm_bringup import ros2run

MARKER = os.path.join("share", "ament_index", "resource_index", "packages")


def make_prefix(root, name, packages):
    """A fake install prefix: packages = {pkg: {relative exe path: script text or None (not executable)}}."""
    prefix = root / name
    (prefix / MARKER).mkdir(parents=True)
    for pkg, exes in packages.items():
        (prefix / MARKER / pkg).write_text("")
        for rel, text in exes.items():
            p = prefix / "lib" / pkg / rel
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_text(text if text is not None else "not executable\n")
            if text is not None:
                p.chmod(p.stat().st_mode | stat.S_IXUSR | stat.S_IXGRP | stat.S_IXOTH)
    return str(prefix)


ECHO = "#!/bin/sh\nprintf '%s\\n' \"$@\"\nexit ${EXIT_WITH:-0}\n"
SELF_KILL = "#!/bin/sh\nkill -${SIG} $$\n"


@pytest.fixture
def prefixes(tmp_path):
    a = make_prefix(tmp_path, "a", {"pkg_a": {"tool": ECHO, "notexe": None, ".hidden/tool2": ECHO,
                                               "sub/dup": ECHO, "sub2/dup": ECHO, "killer": SELF_KILL}})
    b = make_prefix(tmp_path, "b", {"pkg_a": {"other": ECHO}, "pkg_b": {"tool": ECHO}})
    return {"AMENT_PREFIX_PATH": os.pathsep.join([a, "", b]), "a": a, "b": b}


def run_cli(args, env_extra):
    env = dict(os.environ, **{k: v for k, v in env_extra.items() if k == "AMENT_PREFIX_PATH"})
    env.update({k: v for k, v in env_extra.items() if k in ("EXIT_WITH", "SIG")})
    return subprocess.run([sys.executable, "-m", "umm_bringup.ros2run"] + args, env=env,
                          capture_output=True, text=True, timeout=60)


def test_first_prefix_with_the_marker_wins(prefixes):
    env = {"AMENT_PREFIX_PATH": prefixes["AMENT_PREFIX_PATH"]}
    assert ros2run.package_prefix("pkg_a", env) == prefixes["a"]
    assert ros2run.package_prefix("pkg_b", env) == prefixes["b"]
    # pkg_a's executables come only from the first prefix holding its marker
    assert ros2run.executable_path("pkg_a", "tool", env) == os.path.join(prefixes["a"], "lib", "pkg_a", "tool")
    with pytest.raises(ros2run.NoExecutable):
        ros2run.executable_path("pkg_a", "other", env)


def test_walk_skips_dot_directories_and_non_executables(prefixes):
    env = {"AMENT_PREFIX_PATH": prefixes["AMENT_PREFIX_PATH"]}
    names = [os.path.relpath(p, os.path.join(prefixes["a"], "lib", "pkg_a"))
             for p in ros2run.executable_paths("pkg_a", env)]
    assert names == ["killer", "tool", os.path.join("sub", "dup"), os.path.join("sub2", "dup")]


def test_error_texts_and_exit_codes(prefixes):
    r = run_cli(["nope", "tool"], prefixes)
    assert r.returncode == 1 and r.stderr.strip() == "Package 'nope' not found"
    r = run_cli(["pkg_a", "missing"], prefixes)
    assert r.returncode == 1 and r.stderr.strip() == "No executable found"
    r = run_cli(["pkg_a", "notexe"], prefixes)
    assert r.returncode == 1 and r.stderr.strip() == "No executable found"
    r = run_cli(["pkg_a", "dup"], prefixes)
    lib = os.path.join(prefixes["a"], "lib", "pkg_a")
    assert r.returncode == 1
    assert r.stderr.strip().splitlines() == ["Multiple executables found:",
                                             f"- {os.path.join(lib, 'sub', 'dup')}",
                                             f"- {os.path.join(lib, 'sub2', 'dup')}"]


def test_unset_prefix_path_is_an_environment_error():
    with pytest.raises(EnvironmentError, match="AMENT_PREFIX_PATH"):
        ros2run.package_prefix("umm_sim", {})


def test_arguments_pass_through_untouched_and_exit_code_returned(prefixes):
    args = ["--ros-args", "-r", "__node:=x", "--params-file", "f.yaml", "-p", "a:=[1, 2]", "--", "plain word"]
    r = run_cli(["pkg_a", "tool"] + args, prefixes)
    assert r.returncode == 0
    assert r.stdout.splitlines() == args
    r = run_cli(["pkg_a", "tool"], dict(prefixes, EXIT_WITH="3"))
    assert r.returncode == 3
    assert r.stdout.strip() == "[ros2run]: Process exited with failure 3"


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_signal_death_is_reported_by_name(prefixes, sig):
    r = run_cli(["pkg_a", "killer"], dict(prefixes, SIG=str(int(sig))))
    assert r.stdout.strip() == f"[ros2run]: {signal.strsignal(sig)}"
    # ros2cli hands the negative child code to sys.exit: the shell sees it modulo 256
    assert r.returncode == (-int(sig)) % 256


def test_command_line_uses_ros2_run_when_it_exists(prefixes, tmp_path):
    env = {"AMENT_PREFIX_PATH": prefixes["AMENT_PREFIX_PATH"], "PATH": str(tmp_path)}
    assert ros2run.have_ros2(env) is None
    assert ros2run.command("pkg_b", "tool", ["--ros-args"], env) == [
        os.path.join(prefixes["b"], "lib", "pkg_b", "tool"), "--ros-args"]
    fake = tmp_path / "ros2"
    fake.write_text("#!/bin/sh\n")
    fake.chmod(0o755)
    assert ros2run.have_ros2(env) == str(fake)
    assert ros2run.command("pkg_b", "tool", ["--ros-args"], env) == ["ros2", "run", "pkg_b", "tool", "--ros-args"]


def test_the_projects_nodes_resolve_in_the_colcon_install():
    assert os.environ.get("AMENT_PREFIX_PATH"), "run the tests through ./test.sh (colcon install sourced)"
    for pkg, exe in [("umm_sim", "sim_node"), ("umm_dynamics", "idp_node"), ("umm_observer", "observer_node"),
                     ("umm_controller", "controller_node"), ("umm_controller", "reference_node"),
                     ("umm_bringup", "recorder_node")]:
        path = ros2run.executable_path(pkg, exe)
        assert path.endswith(os.path.join("lib", pkg, exe)) and os.access(path, os.X_OK)
