"""`ros2 run` without ros2cli: the same package lookup, executable search, argument passing,
messages and exit codes as ``ros2run`` (ros2/ros2cli, jazzy), for machines where only the
rclpy wheels exist. No rclpy, no ament_index_python needed (the lookup is re-implemented
from ``AMENT_PREFIX_PATH`` exactly as ``ament_index_python.get_package_prefix`` does it).

    python -m umm_bringup.ros2run PKG EXE [ARGS...]     # behaves like: ros2 run PKG EXE [ARGS...]

The launcher uses :func:`command` to build a node's command line: ``ros2 run PKG EXE ...``
when a ``ros2`` command is on PATH, else the resolved executable itself with the same argv.
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys

RESOURCE_DIR = os.path.join("share", "ament_index", "resource_index", "packages")


class PackageNotFound(Exception):
    def __init__(self, package_name: str):
        super().__init__(f"Package '{package_name}' not found")
        self.package_name = package_name


class MultipleExecutables(Exception):
    def __init__(self, paths):
        self.paths = list(paths)
        super().__init__("Multiple executables found:" + "".join(f"\n- {p}" for p in self.paths))


class NoExecutable(Exception):
    def __init__(self, package_name: str, executable_name: str):
        super().__init__("No executable found")
        self.package_name = package_name
        self.executable_name = executable_name


def search_paths(env=None) -> list[str]:
    """``AMENT_PREFIX_PATH`` split on os.pathsep (empty entries dropped), as ament_index does;
    unset or empty: EnvironmentError with ament_index_python's text."""
    env = os.environ if env is None else env
    value = env.get("AMENT_PREFIX_PATH", "")
    if not value:
        raise EnvironmentError("Environment variable 'AMENT_PREFIX_PATH' is not set or empty")
    return [p for p in value.split(os.pathsep) if p]


def package_prefix(package_name: str, env=None) -> str:
    """The first prefix P of AMENT_PREFIX_PATH with the marker P/share/ament_index/resource_index/packages/PKG."""
    for prefix in search_paths(env):
        if os.path.isfile(os.path.join(prefix, RESOURCE_DIR, package_name)):
            return prefix
    raise PackageNotFound(package_name)


def executable_paths(package_name: str, env=None) -> list[str]:
    """Every executable file under P/lib/PKG: walked sorted, dot-directories skipped."""
    base = os.path.join(package_prefix(package_name, env), "lib", package_name)
    found = []
    for dirpath, dirnames, filenames in os.walk(base):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))
        for filename in sorted(filenames):
            path = os.path.join(dirpath, filename)
            if os.access(path, os.X_OK):
                found.append(path)
    return found


def executable_path(package_name: str, executable_name: str, env=None) -> str:
    """The one executable named EXE of PKG; PackageNotFound, NoExecutable or MultipleExecutables."""
    matches = [p for p in executable_paths(package_name, env) if os.path.basename(p) == executable_name]
    if not matches:
        raise NoExecutable(package_name, executable_name)
    if len(matches) > 1:
        raise MultipleExecutables(matches)
    return matches[0]


def have_ros2(env=None) -> str | None:
    """Path of a ``ros2`` command on PATH (a real ROS 2 install), or None."""
    env = os.environ if env is None else env
    return shutil.which("ros2", path=env.get("PATH"))


def command(package_name: str, executable_name: str, argv: list[str], env=None,
            use_ros2: bool | None = None) -> list[str]:
    """The command line that runs PKG EXE with ``argv``: ``ros2 run`` if available (or
    ``use_ros2`` is True), else the resolved executable (errors as ros2run raises them)."""
    if use_ros2 is None:
        use_ros2 = have_ros2(env) is not None
    if use_ros2:
        return ["ros2", "run", package_name, executable_name] + list(argv)
    return [executable_path(package_name, executable_name, env)] + list(argv)


def run_executable(path: str, argv: list[str]) -> int:
    """Run ``[path] + argv`` with the inherited environment, wait (a Ctrl-C reaches the child
    through the process group, so keep waiting), report a failure as ros2run does."""
    process = subprocess.Popen([path] + list(argv))
    while process.returncode is None:
        try:
            process.communicate()
        except KeyboardInterrupt:
            pass
    rc = process.returncode
    if rc != 0:
        if -rc in signal.valid_signals() and os.name == "posix":
            print(f"[ros2run]: {signal.strsignal(-rc)}")
        else:
            print(f"[ros2run]: Process exited with failure {rc}")
    return rc


def main(argv: list[str] | None = None) -> int | str:
    """``ros2 run PKG EXE [ARGS...]``: the return value goes to sys.exit (a string: printed to
    stderr, exit 1, as ros2cli does with a command's error text)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if len(argv) < 2 or argv[0] in ("-h", "--help"):
        print("usage: ros2run PKG EXE [ARGS...]  (same as `ros2 run`)", file=sys.stderr)
        return 2
    pkg, exe, rest = argv[0], argv[1], argv[2:]
    try:
        path = executable_path(pkg, exe)
    except (PackageNotFound, MultipleExecutables, NoExecutable) as exc:
        return str(exc)
    return run_executable(path, rest)


if __name__ == "__main__":
    sys.exit(main())
