"""What the launcher's tests share: the repository, the paper circle, and a look for orphan
processes of a run (by their ROS_DOMAIN_ID)."""
import os
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
CIRCLE = ROOT / "config/scenarios/paper_circle.yaml"


def processes_in_domain(domain):
    """PIDs of live processes whose environment has ROS_DOMAIN_ID=<domain> (orphans of a run)."""
    found = []
    for e in os.listdir("/proc"):
        if not e.isdigit() or int(e) == os.getpid():
            continue
        try:
            env = open(f"/proc/{e}/environ", "rb").read().split(b"\0")
            state = open(f"/proc/{e}/stat", "rb").read().rsplit(b")", 1)[1].split()[0]
        except OSError:
            continue
        if f"ROS_DOMAIN_ID={domain}".encode() in env and state != b"Z":
            found.append(int(e))
    return found
