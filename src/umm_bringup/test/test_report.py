"""The report's observer metrics on synthetic data with analytic expectations (no ROS, no bags):
alarm episodes from diagnostic level sequences (false alarms before the fault, latency to the
first rising edge at or after it, "already flagged"), and issue 4's normalised RMS error against
the true D of NOTES.md section 1 (nominal Coulomb Mfr sign(alpha'))."""
import math
from pathlib import Path

import numpy as np
import pytest

from umm_bringup import report as R

ROOT = Path(__file__).resolve().parents[3]

OK, WARN, ERROR = 0, 1, 2
TF = 2.0


def summary(levels, fault=TF, first=None):
    return R.detection_summary(levels, fault, first)


# ------------------------------------------------------------------ detection edges
def test_clean_detection_after_the_fault():
    s = summary([(0.0, OK), (1.0, OK), (2.0, OK), (2.093, WARN), (3.0, WARN)])
    assert s["false_alarms"] == 0 and not s["flagged_at_fault"]
    assert s["latency"] == pytest.approx(0.093, abs=1e-12)
    assert R._latency(s, TF) == "93 ms"


def test_false_alarm_cleared_before_the_fault_is_counted_and_latency_is_after_the_fault():
    s = summary([(0.0, OK), (0.5, WARN), (0.6, ERROR), (0.7, OK), (2.1, WARN)])
    assert s["rising_edges"] == [0.5, 2.1]
    assert s["false_alarms"] == 1 and not s["flagged_at_fault"]
    assert s["latency"] == pytest.approx(0.1, abs=1e-12)


def test_already_flagged_at_the_fault_is_said_not_a_negative_latency():
    s = summary([(0.0, OK), (1.985, WARN), (2.5, ERROR), (3.0, WARN)])
    assert s["false_alarms"] == 1
    assert s["flagged_at_fault"] and s["flagged_since"] == 1.985
    assert s["latency"] is None
    assert R._latency(s, TF) == "already flagged (false alarm at 1.985 s)"


def test_already_flagged_then_cleared_and_raised_again():
    s = summary([(0.0, OK), (1.984, WARN), (2.021, OK), (2.068, WARN)])
    assert s["false_alarms"] == 1 and s["flagged_at_fault"]
    assert s["latency"] == pytest.approx(0.068, abs=1e-12)
    assert R._latency(s, TF) == "already flagged (false alarm at 1.984 s); cleared, raised again after 68 ms"


def test_warn_error_changes_and_repeated_statuses_are_one_episode():
    levels = [(0.0, OK), (0.0, OK), (0.4, WARN), (0.4, WARN), (0.45, ERROR), (0.5, WARN), (0.9, WARN),
              (1.0, OK), (1.0, OK), (1.2, ERROR), (1.3, OK), (2.2, ERROR)]
    s = summary(levels)
    assert s["rising_edges"] == [0.4, 1.2, 2.2]
    assert s["false_alarms"] == 2 and not s["flagged_at_fault"]
    assert s["latency"] == pytest.approx(0.2, abs=1e-12)
    assert R._false_alarms(s) == "2 (at 0.400, 1.200 s)"


@pytest.mark.parametrize("t_edge", [2.0, math.nextafter(2.0, 0.0), 2.0000000000000004])
def test_a_rise_at_the_fault_instant_is_a_detection_with_zero_latency(t_edge):
    s = summary([(0.0, OK), (1.999, OK), (t_edge, WARN)])
    assert s["false_alarms"] == 0 and not s["flagged_at_fault"]
    assert s["latency"] == pytest.approx(0.0, abs=1e-6) and s["latency"] >= 0.0


def test_rise_one_sample_before_the_fault_is_a_false_alarm():
    s = summary([(0.0, OK), (1.999, WARN)])
    assert s["false_alarms"] == 1 and s["flagged_at_fault"] and s["latency"] is None


def test_first_status_already_warn_is_a_rising_edge():
    s = summary([(2.3, WARN)])         # the detector starts OK: the first WARN is an edge
    assert s["rising_edges"] == [2.3] and s["latency"] == pytest.approx(0.3)


def test_lost_level_change_status_uses_the_detectors_first_detection():
    # the status of the raise at 2.05 s was lost; the next periodic one (3.0 s) shows WARN
    s = summary([(0.0, OK), (1.0, OK), (3.0, WARN)], first=2.05)
    assert s["latency"] == pytest.approx(0.05, abs=1e-12)
    # first_detection before the fault with the raise unseen: a false alarm in force at the fault
    s = summary([(0.0, OK), (3.0, WARN)], first=1.9)
    assert s["false_alarms"] == 1 and s["flagged_at_fault"] and s["flagged_since"] == 1.9
    # consistent first_detection changes nothing
    assert summary([(0.0, OK), (2.1, WARN)], first=2.1)["rising_edges"] == [2.1]


def test_unsorted_statuses_are_ordered_by_stamp():
    s = summary([(2.1, WARN), (0.0, OK), (1.0, OK)])
    assert s["rising_edges"] == [2.1] and s["false_alarms"] == 0


def test_not_detected_and_no_fault():
    s = summary([(0.0, OK), (3.0, OK)])
    assert s["latency"] is None and R._latency(s, TF) == "not detected"
    s = summary([(0.0, OK), (0.5, WARN), (0.6, OK), (1.5, WARN)], fault=None)
    assert s["false_alarms"] == 2 and R._latency(s, None) == "no fault in the run"


def test_alarm_levels_take_only_the_joints_observer_status():
    run = R.RunData(directory="", label="", path="sine", mode="acd_observer", t=np.zeros(0),
                    tool=np.zeros((0, 3)), tool_source="", ref_t=np.zeros(0), ref_p=np.zeros((0, 3)))
    run.diagnostics = [
        (0.0, "observer_node: joint1", OK, "ok", {"first_detection_s": "nan"}),
        (0.5, "observer_node: joint12", WARN, "", {}),
        (0.6, "controller_node: joint1", WARN, "", {}),
        (0.7, "observer_node: inputs", WARN, "", {}),
        (2.2, "observer_node: joint1", WARN, "", {"first_detection_s": "2.2"}),
    ]
    samples, first = R.alarm_levels(run, "joint1")
    assert samples == [(0.0, OK), (2.2, WARN)] and first == 2.2


# ------------------------------------------------------------------ accuracy
IP, KV, MFR, WIDTH = 100.0, 0.005, 0.06, 0.1


def nominal_drive():
    """One drive with the nominal kv and Mfr above (the rest from the paper's drives)."""
    from dataclasses import replace

    from umm_dynamics import load_drives
    d = load_drives(str(ROOT / "config/paper_drives.yaml"), ["joint1", "joint2", "joint3"])
    one = {k: getattr(d, k)[:1] for k in ("J", "R", "L", "kg", "ip", "kw", "km", "u_max", "i_max")}
    return replace(d, joint_names=("j1",), kv=np.array([KV]), Mfr=np.array([MFR]), **one)


def synthetic_run(d_hat_of):
    """One joint: alpha' = 30 sin(2 pi t) rad/s (reversals at 0.5 s, 1 s), plant Coulomb
    1.2 Mfr tanh(alpha'/w) (smoothed, 20 % above nominal), nominal viscous, an arm-load error."""
    t = np.arange(0.0, 1.5 + 1e-9, 1e-3)
    a = 30.0 * np.sin(2 * np.pi * t)
    load = 0.02 * np.cos(3 * t)              # rotor side, N m
    P = IP * 0.015 * np.cos(3 * t)           # computed P, output shaft
    truth = {"t": t, "viscous.j1": KV * a, "coulomb.j1": 1.2 * MFR * np.tanh(a / WIDTH),
             "arm_load.j1": load, "kv.j1": np.full_like(t, KV), "Mfr.j1": np.full_like(t, 1.2 * MFR)}
    # D of NOTES.md section 1, output shaft: all that eq. 1 with Mc = Mfr sign(alpha') does not know
    d_true = IP * (1.2 * MFR * np.tanh(a / WIDTH) - MFR * np.sign(a) + load) - P
    run = R.RunData(directory="", label="", path="sine", mode="acd_observer", t=t, tool=np.zeros((len(t), 3)),
                    tool_source="ground_truth", ref_t=t, ref_p=np.zeros((len(t), 3)), joint_names=["j1"])
    run.truth = truth
    run.idp = (t, P[:, None])
    run.ip = np.array([IP])
    run.nominal = nominal_drive()
    run.d_hat = (t, d_hat_of(t, d_true)[:, None])
    return run, d_true


def test_true_disturbance_uses_the_nominal_sign_coulomb():
    run, d_true = synthetic_run(lambda t, d: d)
    t, d = R.true_disturbance(run)
    np.testing.assert_allclose(d[:, 0], d_true, rtol=0, atol=1e-12)


def test_nrms_is_exact_and_ignores_the_first_50_ms():
    # exact estimate except a large error in the first 50 ms: NRMS 0
    run, _ = synthetic_run(lambda t, d: np.where(t < 0.05 - 1e-9, d + 100.0, d))
    st = R.observer_stats(run)
    assert st["nrms"][0] == pytest.approx(0.0, abs=1e-12) and st["window_s"] == 0.05
    # 5 % gain error: NRMS = 5 % exactly, max error = 5 % of max |D| over the window
    run, d_true = synthetic_run(lambda t, d: 1.05 * d)
    st = R.observer_stats(run)
    keep = run.t >= 0.05 - 1e-9
    assert st["nrms"][0] == pytest.approx(0.05, rel=1e-9)
    assert st["rms_true"][0] == pytest.approx(np.sqrt(np.mean(d_true[keep] ** 2)), rel=1e-12)
    assert st["max_err"][0] == pytest.approx(0.05 * np.max(np.abs(d_true[keep])), rel=1e-9)


def test_observer_table_marks_the_10_percent_goal():
    good, _ = synthetic_run(lambda t, d: 1.05 * d)
    bad, _ = synthetic_run(lambda t, d: 1.2 * d)
    bad.path = "circle"
    rows = R.observer_table([good, bad])
    assert "NRMS error" in rows[0] and "<= 10 %" in rows[0]
    assert "| sine | acd_observer | j1 | 5.0 % | pass |" in rows[2]
    assert "| circle | acd_observer | j1 | 20.0 % | **miss** |" in rows[3]
    assert rows[2].endswith("| 0 | no fault in the run |")     # constant kv, Mfr: no fault instant
