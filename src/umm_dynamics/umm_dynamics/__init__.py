"""umm_dynamics: hydrodynamic inverse dynamics of an underwater arm and its DC drive model.

    from umm_dynamics import load_arm, load_drives
    arm = load_arm("config/paper_arm.urdf", "config/paper_arm_hydro.yaml")
    P = arm.inverse_dynamics(q, qd, qdd)      # output-shaft N m (paper eq. 3)
    drives = load_drives("config/paper_drives.yaml", arm.joint_names)   # paper eq. 1
"""
from .config import ConfigError, load_yaml
from .drive import Drives, load_drives
from .model import Arm, load_arm

__all__ = ["Arm", "ConfigError", "Drives", "load_arm", "load_drives", "load_yaml"]
