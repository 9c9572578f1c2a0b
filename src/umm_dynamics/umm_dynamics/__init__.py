"""umm_dynamics: the arm in water and its DC drives, ROS-free (only ``idp_node`` imports rclpy).

    from umm_dynamics import load_arm, load_drives
    arm = load_arm("config/paper_arm.urdf", "config/paper_arm_hydro.yaml")
    P = arm.inverse_dynamics(q, qd, qdd)      # output-shaft N m (paper eq. 3)
    drives = load_drives("config/paper_drives.yaml", arm.joint_names)   # paper eq. 1
"""
from .drive import Drives, load_drives
from .model import Arm, load_arm

__all__ = ["Arm", "Drives", "load_arm", "load_drives"]
