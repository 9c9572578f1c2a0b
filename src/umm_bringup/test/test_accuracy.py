"""The issue's accuracy goals on the full paper circle, through the nodes themselves (in one
process, lockstep, recorded) and judged from the bag by the report's analysis: acd_observer_ff
below 1 mm after 0.5 s, every observer's NRMS error below 10 %."""
from pathlib import Path

import numpy as np
import pytest

from umm_bringup import report
from umm_bringup.inprocess import run_in_process

ROOT = Path(__file__).resolve().parents[3]


@pytest.mark.slow
def test_circle_feedforward_mode_below_1mm_and_observer_nrms_below_10_percent(tmp_path):
    bag = tmp_path / "circle_ff"
    run_in_process(str(ROOT / "config/scenarios/paper_circle.yaml"), "acd_observer_ff", run_dir=str(bag),
                   domain_id=61)
    run = report.read_bag(str(bag))
    assert run.path == "circle" and run.mode == "acd_observer_ff"
    assert report.error_stats(run)["max_mm"] < 1.0
    obs = report.observer_stats(run)
    assert obs is not None and np.all(obs["nrms"] < 0.10), obs["nrms"]
