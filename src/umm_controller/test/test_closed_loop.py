"""Closed loop on umm_sim's plant (no ROS): the issue's accuracy goals against ground truth."""
import numpy as np
import pytest

import closed_loop as cl


@pytest.mark.slow
def test_circle_feedforward_mode_below_1mm_and_observer_nrms_below_10_percent():
    r = cl.run("config/scenarios/paper_circle.yaml", "acd_observer_ff")
    assert cl.summary(r, 0.5)["max_mm"] < 1.0
    assert np.all(cl.observer_nrms(r, 0.05) < 0.10)
    assert np.all(np.isfinite(r["u"]))
