"""umm_sim tests: ROS domain ids 20-29 are this package's (no cross-talk with other packages)."""
import os

os.environ.setdefault("ROS_DOMAIN_ID", "20")
ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..", ".."))
os.environ.setdefault("UMM_ROOT", ROOT)
