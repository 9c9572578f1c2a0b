"""The launcher's processes: a ROS_DOMAIN_ID held per run, each node started in its own process
group with its log file, and stopped as launch does (docs/launcher.md, "Stop" and "No
cross-talk, no leftovers")."""
from __future__ import annotations

import fcntl
import os
import signal
import subprocess
import tempfile
import time

DOMAIN_RANGE = (70, 101)   # <= 101: higher ids overlap Linux's ephemeral ports; tests use 20-69
STOP_TIMEOUT = 5.0
EXIT_FAILED = 1
EXIT_CONFIG = 2
EXIT_INTERRUPTED = 130


class LaunchError(RuntimeError):
    """A run failed: ``node`` (may be None) is the culprit, ``tail`` the end of its log."""

    def __init__(self, message: str, node: str | None = None, tail: str = "", code: int = EXIT_FAILED):
        super().__init__(message)
        self.node = node
        self.tail = tail
        self.code = code

    def report(self) -> str:
        text = f"launch_experiment: {self}"
        if self.tail:
            text += f"\n---- last lines of {self.node}'s log ----\n{self.tail}\n----"
        return text


# ------------------------------------------------------------------ domains
class DomainLock:
    """A ROS_DOMAIN_ID of DOMAIN_RANGE held for one run (flock on a file per id, so parallel
    launchers, and other users of the range, never share one)."""

    def __init__(self, domain_id: int | None = None, lock_dir: str | None = None):
        self.lock_dir = lock_dir or os.path.join(tempfile.gettempdir(), "umm_domains")
        os.makedirs(self.lock_dir, exist_ok=True)
        ids = [domain_id] if domain_id is not None else self._candidates()
        self.fd = None
        for d in ids:
            fd = os.open(os.path.join(self.lock_dir, f"{d}.lock"), os.O_RDWR | os.O_CREAT, 0o666)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                os.close(fd)
                continue
            self.fd, self.domain_id = fd, d
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
            break
        if self.fd is None:
            if domain_id is not None:
                raise LaunchError(f"ROS_DOMAIN_ID {domain_id} is in use by another run "
                                  f"(lock file {self.lock_dir}/{domain_id}.lock)")
            raise LaunchError(f"no free ROS_DOMAIN_ID in {ids[0]}..{ids[-1]} (lock files in {self.lock_dir})")

    def _candidates(self) -> list[int]:
        lo, hi = DOMAIN_RANGE
        span = hi - lo + 1
        start = (os.getpid() + int(time.time())) % span   # spread consecutive runs over the range
        return [lo + (start + k) % span for k in range(span)]

    def release(self) -> None:
        if self.fd is not None:
            fcntl.flock(self.fd, fcntl.LOCK_UN)
            os.close(self.fd)
            self.fd = None


# ------------------------------------------------------------------ processes
def child_env(domain_id: int, log_dir: str) -> dict:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env["ROS_LOG_DIR"] = os.path.join(log_dir, "ros")
    env["PYTHONUNBUFFERED"] = "1"
    env["RCUTILS_COLORIZED_OUTPUT"] = "0"
    env.setdefault("UMM_ROOT", os.getcwd())
    return env


class NodeProcess:
    def __init__(self, spec, argv: list, env: dict, log_path: str, cwd: str):
        self.spec = spec
        self.name = spec.name
        self.argv = argv
        self.log_path = log_path
        self._log = open(log_path, "wb")
        self._log.write(("$ " + " ".join(argv) + "\n").encode())
        self._log.flush()
        self.proc = subprocess.Popen(argv, env=env, cwd=cwd, stdout=self._log, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, start_new_session=True)
        self.pgid = self.proc.pid

    def poll(self):
        return self.proc.poll()

    def signal(self, sig) -> None:
        try:
            os.killpg(self.pgid, sig)
        except ProcessLookupError:
            pass

    def group_alive(self) -> bool:
        try:
            os.killpg(self.pgid, 0)
            return True
        except ProcessLookupError:
            return False
        except PermissionError:
            return True

    def tail(self, lines: int = 20) -> str:
        self._log.flush()
        try:
            with open(self.log_path, "rb") as f:
                data = f.read().decode("utf-8", "replace").splitlines()
        except OSError:
            return ""
        return "\n".join(data[-lines:])

    def close(self) -> None:
        if not self._log.closed:
            self._log.close()


def describe_exit(rc: int | None) -> str:
    if rc is None:
        return "still running"
    if rc < 0:
        return f"killed by {signal.Signals(-rc).name}"
    return f"exit code {rc}"


def stop(processes: list, timeout: float = STOP_TIMEOUT, log=None) -> dict:
    """Stop these processes as launch does: SIGINT, SIGTERM after ``timeout``, SIGKILL after
    ``timeout`` more; each signal goes to the node's whole process group (``ros2 run`` and its
    child). Waits until every group is gone. Returns {name: exit code}."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        alive = [p for p in processes if p.poll() is None]
        if not alive:
            break
        if sig != signal.SIGINT and log:
            log(f"{', '.join(p.name for p in alive)} still running: {signal.Signals(sig).name}")
        for p in alive:
            p.signal(sig)
        t_end = time.monotonic() + (timeout if sig != signal.SIGKILL else 10.0)
        while time.monotonic() < t_end and any(p.poll() is None for p in alive):
            time.sleep(0.02)
    for p in processes:
        if p.poll() is None:
            p.proc.wait(timeout=5)
        # children that outlived their group leader (e.g. ros2 run's node): kill the group
        t_end = time.monotonic() + 2.0
        while p.group_alive() and time.monotonic() < t_end:
            p.signal(signal.SIGKILL)
            time.sleep(0.02)
        p.close()
    return {p.name: p.poll() for p in processes}
