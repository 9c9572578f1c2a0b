#!/usr/bin/env python3
"""The floor of the paper's structure (acd, acd_observer): tool error of the nominal loop,
eq. 20 + the paper's PID (umm_controller.nominal_loop), on the paper's paths, after 0.5 s.
What an exact compensator would leave (docs/controller.md). After scripts/setup.sh:

    python scripts/nominal_floor.py
"""
import numpy as np

from umm_controller.nominal_loop import nominal_loop
from umm_controller.reference_node import build_reference
from umm_dynamics import load_drives


def main() -> int:
    for name in ("sine", "circle"):
        sc, arm, _path, ref = build_reference(f"config/scenarios/paper_{name}.yaml")
        d = load_drives(sc.drives, arm.joint_names)
        t, q = nominal_loop(d, ref, 10.0, 0.01, 0.4, sc.control_period)
        e = 1e3 * np.array([np.linalg.norm(arm.tool_position(q[k]) - arm.tool_position(ref.q[k]))
                            for k in range(len(t))])
        s = t >= 0.5
        print(f"{name}: max {e[s].max():.2f} mm at {t[s][np.argmax(e[s])]:.3f} s, "
              f"RMS {np.sqrt(np.mean(e[s] ** 2)):.2f} mm")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
