"""The installed packages stand on their own (issue 11): ``sim_node`` started from a directory
outside the repository, with only ``install/setup.bash`` sourced (no UMM_ROOT, no venv
activation), finds its default scenario, arm and drives in share/umm_common/config and comes
up (waiting for a controller), instead of failing on a relative path."""
import os
import signal
import subprocess
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]


def test_sim_node_from_outside_the_repository_finds_its_default_files(tmp_path):
    exe = ROOT / "install" / "umm_sim" / "lib" / "umm_sim" / "sim_node"
    assert exe.is_file(), "build first: scripts/setup.sh (./test.sh does)"
    script = f"source {ROOT / 'install' / 'setup.bash'} && cd {tmp_path} && exec {exe}"
    env = {"PATH": "/usr/bin:/bin", "HOME": os.environ.get("HOME", "/root"), "ROS_DOMAIN_ID": "62"}
    proc = subprocess.Popen(["bash", "-c", script], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            start_new_session=True)
    try:
        t0 = time.monotonic()
        while time.monotonic() - t0 < 8 and proc.poll() is None:   # loaded and waiting by then
            time.sleep(0.5)
        assert proc.poll() is None, proc.stdout.read().decode()
        os.killpg(proc.pid, signal.SIGINT)
        out = proc.communicate(timeout=30)[0].decode()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert "ERROR" not in out and "not found" not in out, out
    assert proc.returncode == 0, out
    assert not any(tmp_path.iterdir())               # nothing written to the current directory
