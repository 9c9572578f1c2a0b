#!/usr/bin/env python3
"""Compile, and cache on disk, the numba kernels of the packages importable from here, so
the first node start and the first test do not each spend ~10-20 s compiling.

scripts/setup.sh runs it after each colcon build, once for install/ and once for src/ (numba
keys its cache by source file, and those are two copies)."""
import os
import sys

import numpy as np

root = os.environ.get("UMM_ROOT") or os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
from umm_dynamics import load_arm, load_drives  # noqa: E402

arm = load_arm(os.path.join(root, "config/paper_arm.urdf"), os.path.join(root, "config/paper_arm_hydro.yaml"))
drives = load_drives(os.path.join(root, "config/paper_drives.yaml"), arm.joint_names)
z = np.zeros(arm.n)
arm.inverse_dynamics(z, z, z)
arm.mass_matrix(z)
arm.forward_dynamics(z, z, z)
arm.breakdown(z, z, z)
arm.tool_position(z)
arm.with_options(segments=10).inverse_dynamics(z, z, z)
from umm_dynamics import trajectory  # noqa: E402
trajectory.warm_up(arm.n)
try:
    from umm_sim.plant import Plant
except ImportError:
    Plant = None
if Plant is not None:
    from dataclasses import replace
    plant = Plant(arm.scaled(1.2, 1.2, 1.2), drives)
    plant.advance(z, 0.001)                                               # the voltage step (advance_voltage)
    plant.truth_into(np.empty(3 + 3 * arm.n))                             # the ground truth (truth_into)
    looped = replace(drives, current_bandwidth=np.full(arm.n, 1000.0))   # and the generic one (current loop)
    Plant(arm.scaled(1.2, 1.2, 1.2), looped, command_interface="current").advance(z, 0.001)
try:
    from umm_observer.observer import rehearse as observer_rehearse
except ImportError:
    observer_rehearse = None
if observer_rehearse is not None:       # both observers' and the detector's kernels, the CUSUM after its learning
    observer_rehearse(drives)
try:
    from umm_controller.control import warm_up as controller_warm_up
except ImportError:
    controller_warm_up = None
if controller_warm_up is not None:      # the PID's, the inversion's and the identification's kernels
    controller_warm_up(drives)
print(f"[setup] numba kernels compiled for {os.path.dirname(sys.modules['umm_dynamics'].__file__)}")
