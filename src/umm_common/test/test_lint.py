"""Lint as tests, as ROS packages do with ament_flake8: ruff's pyflakes and pycodestyle rules
(F: undefined names, unused imports and variables, redefinitions; E, W: pycodestyle's errors and
warnings, syntax errors and lines over 120 characters included; E741 ignored, since ``l`` and
``I`` are the paper's notation), one test per package (its tests included) plus the scripts and
benchmarks. Configuration: ruff.toml."""
import os
import shutil
import subprocess
import sys

import pytest

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..", ".."))
TARGETS = sorted(d for d in os.listdir(os.path.join(ROOT, "src")) if d.startswith("umm_")) + [
    "scripts", "benchmarks"]


def _ruff():
    exe = shutil.which("ruff") or os.path.join(os.path.dirname(sys.executable), "ruff")
    if not os.path.exists(exe):
        pytest.fail("ruff is not installed: it is pinned in requirements.txt (scripts/setup.sh installs it)")
    return exe


@pytest.mark.parametrize("target", TARGETS)
def test_pyflakes_clean(target):
    path = os.path.join(ROOT, "src", target) if target.startswith("umm_") else os.path.join(ROOT, target)
    if not os.path.isdir(path):
        pytest.skip(f"{target} does not exist")
    r = subprocess.run([_ruff(), "check", "--no-cache", "--config", os.path.join(ROOT, "ruff.toml"), path],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, f"ruff found problems in {target}:\n{r.stdout}{r.stderr}"
