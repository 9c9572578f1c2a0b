"""The report's analysis: pure functions on the arrays of a run (umm_bringup.report reads the
bags and renders figures and tables from these). No plotting, no file I/O; unit-tested in
src/umm_bringup/test/test_report.py.

- tool error against the reference (max / RMS after the transients, the paper's measure);
- the true unmodelled torque D reconstructed from the ground truth, the observers' error against
  it (NRMS, issue 4's accuracy measure) and the detection episodes from /diagnostics;
- real-time figures: state-to-command latency from the bag's receive times, a node's last status.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

SKIP = 0.5      # s: "after transients", the paper's maxima exclude the start
OBS_SKIP = 0.05  # s: observer accuracy "after the first 50 ms" (issue 4)
NRMS_GOAL = 0.10  # normalised RMS error goal of the observers (issue 4)
STAMP_TOL = 5e-7  # s: stamps within this of the fault instant are at it (float seconds of ns stamps)

@dataclass
class RunData:
    directory: str
    label: str
    path: str                 # sine / circle / scenario name
    mode: str
    t: np.ndarray             # s, state times
    tool: np.ndarray          # (m, 3) actual tool position
    tool_source: str          # ground_truth | forward_kinematics
    ref_t: np.ndarray
    ref_p: np.ndarray         # (k, 3)
    joint_names: list = field(default_factory=list)
    truth: dict | None = None           # label -> array (m,)
    d_hat: tuple | None = None          # (t, (m, n)) ip D^ from /observer/diagnosis (else /observer/disturbance)
    d_hat_control: tuple | None = None  # (t, (m, n)) ip D^ from /observer/disturbance (the controller's)
    drive_states: tuple | None = None   # (t, alpha_dot (m, n))
    idp: tuple | None = None            # (t, P (m, n))
    diagnostics: list = field(default_factory=list)  # (t, name, level, message, values)
    ip: float | None = None
    nominal: object | None = None       # umm_dynamics.Drives: the nominal drive model (eq. 1)
    timing: str = "lockstep"            # lockstep | realtime (launch.yaml)
    deployment: str = ""                # separate processes | composed (launch.yaml)
    period: float = 0.001               # s, control period of the run
    command_interface: str = "voltage"  # voltage | current | effort (launch.yaml)
    receive: dict = field(default_factory=dict)   # topic -> (log_time s array) of the bag
    counts: dict = field(default_factory=dict)    # topic -> messages in the bag

    def error(self) -> np.ndarray:
        return np.linalg.norm(self.tool - interpolate(self.ref_t, self.ref_p, self.t), axis=1)


# ------------------------------------------------------------------ reading
def interpolate(t_ref, p_ref, t):
    """Cubic (Catmull-Rom) interpolation of the reference path at times t (held outside)."""
    t = np.clip(np.asarray(t, dtype=float), t_ref[0], t_ref[-1])
    if len(t_ref) < 4:
        return np.column_stack([np.interp(t, t_ref, p_ref[:, i]) for i in range(3)])
    i = np.clip(np.searchsorted(t_ref, t, side="right") - 1, 0, len(t_ref) - 2)
    t0, t1 = t_ref[i], t_ref[i + 1]
    h = t1 - t0
    s = ((t - t0) / h)[:, None]
    p0, p1 = p_ref[i], p_ref[i + 1]
    pm = p_ref[np.maximum(i - 1, 0)]
    pp = p_ref[np.minimum(i + 2, len(t_ref) - 1)]
    tm, tp = t_ref[np.maximum(i - 1, 0)], t_ref[np.minimum(i + 2, len(t_ref) - 1)]
    m0 = ((p1 - pm) / np.maximum(t1 - tm, 1e-12)[:, None]) * h[:, None]
    m1 = ((pp - p0) / np.maximum(tp - t0, 1e-12)[:, None]) * h[:, None]
    s2, s3 = s * s, s * s * s
    return ((2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s) * m0 + (-2 * s3 + 3 * s2) * p1 + (s3 - s2) * m1)


def error_stats(run: RunData) -> dict:
    e = run.error()
    keep = run.t >= SKIP
    after = e[keep] if np.any(keep) else e
    return {"max_mm": 1e3 * float(np.max(after)), "rms_mm": 1e3 * float(np.sqrt(np.mean(after ** 2))),
            "max_all_mm": 1e3 * float(np.max(e))}


def fault_time(run: RunData) -> float | None:
    """First state where the plant's kv or Mfr differ from their initial values (ground truth)."""
    if run.truth is None:
        return None
    first = None
    for c in (k for k in run.truth if k.startswith(("kv.", "Mfr."))):
        v = run.truth[c]
        idx = np.nonzero(np.abs(v - v[0]) > 1e-9 * max(abs(v[0]), 1e-12))[0]
        if idx.size:
            t = float(run.t[idx[0]])
            first = t if first is None else min(first, t)
    return first


def true_disturbance(run: RunData):
    """(t, (m, n)) the true ip D (N m, output shaft), D as NOTES.md section 1 defines it: all the
    nominal drive model (eq. 1, Mc = Mfr sign(alpha')) does not know, i.e. the plant's friction
    (ground truth viscous + coulomb, whatever its shape, e.g. the simulator's Mfr tanh(alpha'/w))
    minus the nominal kv alpha' + Mfr sign(alpha'), plus the error of the computed P (true arm
    load - P of /idp/torques); alpha' = viscous / kv of the ground truth. None if not
    reconstructible."""
    if run.truth is None or run.idp is None or run.nominal is None:
        return None
    names = run.joint_names
    col = lambda g: np.column_stack([run.truth[f"{g}.{j}"] for j in names])  # noqa: E731
    viscous, coulomb, load = col("viscous"), col("coulomb"), col("arm_load")
    kv = col("kv")
    with np.errstate(divide="ignore", invalid="ignore"):
        alpha_dot = np.where(kv > 0, viscous / kv, 0.0)
    if run.drive_states is not None and np.any(kv <= 0):     # no viscous term: the measured speed
        t_ds, v_ds = run.drive_states
        meas = np.column_stack([np.interp(run.t, t_ds, v_ds[:, j]) for j in range(len(names))])
        alpha_dot = np.where(kv > 0, alpha_dot, meas)
    nominal_friction = run.nominal.kv * alpha_dot + run.nominal.coulomb(alpha_dot)   # eq. 1, umm_dynamics
    excess = viscous + coulomb - nominal_friction
    t_idp, p_idp = run.idp
    p_at = np.column_stack([np.interp(run.t, t_idp, p_idp[:, j]) for j in range(len(names))])
    d_rotor = excess + load - p_at / run.ip
    return run.t, d_rotor * run.ip


def alarm_levels(run: RunData, joint: str, node: str = "observer_node") -> tuple:
    """[(t, level)] of the joint's `<node>: <joint>` statuses on /diagnostics, in stamp order
    (stable, so the bag's order breaks ties), and the detector's first_detection_s (or None)."""
    samples, first = [], None
    for ts, name, level, _msg, values in run.diagnostics:
        head, _, task = name.partition(":")
        if head.strip() != node or task.strip() != joint:
            continue
        samples.append((float(ts), int(level)))
        fd = values.get("first_detection_s")
        try:
            fd = float(fd)
        except (TypeError, ValueError):
            fd = float("nan")
        if math.isfinite(fd):
            first = fd if first is None else min(first, fd)
    samples.sort(key=lambda s: s[0])
    return samples, first


def detection_summary(samples, fault_t: float | None, first_detection: float | None = None,
                      tol: float = STAMP_TOL) -> dict:
    """Alarm episodes of one joint from its diagnostic levels [(t, level)] (OK = 0, WARN = 1,
    ERROR = 2; the detector starts OK, so a first status at WARN is a rising edge too).

    An episode starts at a rising edge (OK -> WARN/ERROR; WARN <-> ERROR is the same episode).
    Returns rising_edges (times), false_alarms (edges strictly before the fault), flagged_at_fault
    (the level in force just before the fault instant is not OK) with flagged_since (the start of
    that episode), latency (first edge at or after the fault minus the fault time, s, or None) and
    detection_time. Times within tol of the fault count as at the fault. first_detection (the
    detector's first_detection_s, its own time of its first raise) adds that raise when no status
    shows it (the level-change status was lost and a later periodic one shows the alarm)."""
    def rising(seq):
        found, prev = [], 0
        for t, lvl in seq:
            if prev == 0 and lvl > 0:
                found.append(t)
            prev = lvl
        return found

    samples = sorted(samples, key=lambda s: s[0])
    edges = rising(samples)
    if first_detection is not None and (not edges or first_detection < edges[0] - tol):
        # the status of the first raise is missing: the detector's own time is exact
        samples = sorted(samples + [(first_detection, 1)], key=lambda s: s[0])
        edges = rising(samples)
    out = {"rising_edges": edges, "false_alarms": None, "flagged_at_fault": False, "flagged_since": None,
           "latency": None, "detection_time": None}
    if fault_t is None:
        out["false_alarms"] = len(edges)       # no fault in the run: every alarm is false
        return out
    before = [t for t in edges if t < fault_t - tol]
    out["false_alarms"] = len(before)
    level_before = 0
    for t, lvl in samples:
        if t >= fault_t - tol:
            break
        level_before = lvl
    if before and level_before > 0:
        out["flagged_at_fault"], out["flagged_since"] = True, before[-1]
    after = [t for t in edges if t >= fault_t - tol]
    if after:
        out["detection_time"] = after[0]
        out["latency"] = max(after[0] - fault_t, 0.0)
    return out


def observer_stats(run: RunData) -> dict | None:
    """Per joint (arrays over run.joint_names): RMS of the true ip D, RMS and max of the error
    ip D^ - ip D over t >= OBS_SKIP, nrms = RMS(error) / RMS(true) (issue 4's accuracy metric,
    goal NRMS_GOAL), and per joint name the detection summary (detection_summary) against the
    fault instant of the ground truth."""
    truth = true_disturbance(run)
    if truth is None or run.d_hat is None:
        return None
    t, d = truth
    th, dh = run.d_hat
    dh_at = np.column_stack([np.interp(t, th, dh[:, j]) for j in range(dh.shape[1])])
    # compare where both exist (no held estimate past the last /observer/disturbance)
    keep = (t >= OBS_SKIP - STAMP_TOL) & (t >= th[0] - STAMP_TOL) & (t <= th[-1] + STAMP_TOL)
    if not np.any(keep):
        return None
    err = dh_at[keep] - d[keep]
    rms_err = np.sqrt(np.mean(err ** 2, axis=0))
    rms_true = np.sqrt(np.mean(d[keep] ** 2, axis=0))
    with np.errstate(divide="ignore", invalid="ignore"):
        nrms = np.where(rms_true > 0, rms_err / rms_true, np.nan)
    tf = fault_time(run)
    out = {"rms_err": rms_err, "max_err": np.max(np.abs(err), axis=0), "rms_true": rms_true, "nrms": nrms,
           "t_max_err": t[keep][np.argmax(np.abs(err), axis=0)], "window_s": OBS_SKIP,
           "fault_time": tf, "detections": {}}
    for name in run.joint_names:
        samples, first = alarm_levels(run, name)
        out["detections"][name] = detection_summary(samples, tf, first)
    return out


def forward_kinematics(arm, Q) -> np.ndarray:
    """(m, 3) tool positions, m, of the joint positions ``Q`` (m, n; the arm's joint order):
    Pinocchio's placement of the arm's tool frame (``arm.model``, built from the run's URDF).
    The report's tool position on a bag without /sim/ground_truth (a real drive stack)."""
    import pinocchio as pin
    model = arm.model
    data = model.createData()
    fid = model.getFrameId(arm.tool_frame)
    out = np.empty((len(Q), 3))
    for k, q in enumerate(np.asarray(Q, dtype=float)):
        pin.framesForwardKinematics(model, data, q)
        out[k] = data.oMf[fid].translation
    return out


def estimate_stats(run: RunData) -> dict | None:
    """Per joint, for a run without ground truth (nothing to compare the estimate with): RMS
    and max |ip D^| over t >= OBS_SKIP (N m), the time of the max, and the alarm episodes'
    rising edges from /diagnostics (no fault instant is known, so no false alarm / latency
    split). None without /observer/disturbance."""
    if run.d_hat is None:
        return None
    th, dh = run.d_hat
    keep = th >= OBS_SKIP - STAMP_TOL
    if not np.any(keep):
        return None
    d = dh[keep]
    out = {"rms": np.sqrt(np.mean(d ** 2, axis=0)), "max": np.max(np.abs(d), axis=0),
           "t_max": th[keep][np.argmax(np.abs(d), axis=0)], "window_s": OBS_SKIP, "alarms": {}}
    for name in run.joint_names:
        samples, first = alarm_levels(run, name)
        out["alarms"][name] = detection_summary(samples, None, first)["rising_edges"]
    return out


# ------------------------------------------------------------------ output
def last_status(run: RunData, name: str) -> dict:
    """The key/values of the last /diagnostics status called ``name`` (e.g. "sim_node: drives")."""
    for _t, n, _lvl, _msg, values in reversed(run.diagnostics):
        if n == name:
            return values
    return {}


def bag_latency(run: RunData) -> np.ndarray:
    """State-to-command latency from the bag's receive times (s): each /drive_commands against
    the last /joint_states received before it (the recorder's clock, so its own delivery
    jitter is in it; the simulator's own measurement is on its /diagnostics)."""
    ts, tc = run.receive.get("/joint_states"), run.receive.get("/drive_commands")
    if ts is None or tc is None or ts.size == 0 or tc.size == 0:
        return np.zeros(0)
    ts, tc = np.sort(ts), np.sort(tc)
    k = np.searchsorted(ts, tc, side="right") - 1
    ok = k >= 0
    return tc[ok] - ts[k[ok]]


def run_summary(run: RunData) -> dict:
    """One run in a few numbers (a row of the robustness study, umm_bringup.study): tool error max
    and RMS over t >= SKIP (mm), the observers' NRMS per joint and the worst of them (over t >=
    OBS_SKIP), the false alarms before the fault, the worst detection latency after it (s) and
    how many joints never raised. Plain floats and ints (YAML-safe); observer fields None when
    the run has no observer estimate or no ground truth."""
    s = error_stats(run)
    out = {"max_mm": s["max_mm"], "rms_mm": s["rms_mm"], "nrms": None, "nrms_worst": None,
           "false_alarms": None, "latency_worst_s": None, "undetected": None, "fault_time": fault_time(run)}
    obs = observer_stats(run)
    if obs is None:
        return out
    nrms = [float(x) for x in obs["nrms"]]
    finite = [x for x in nrms if math.isfinite(x)]
    dets = [obs["detections"][name] for name in run.joint_names]
    out.update(nrms=nrms, nrms_worst=max(finite) if finite else None,
               false_alarms=int(sum(d["false_alarms"] or 0 for d in dets)))
    if obs["fault_time"] is not None:
        lat = [d["latency"] for d in dets if d["latency"] is not None]
        out.update(latency_worst_s=float(max(lat)) if lat else None,
                   undetected=int(sum(d["latency"] is None for d in dets)))
    return out
