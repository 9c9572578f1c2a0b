"""The experiment's report from bags only (so it works on a bag recorded on real drives): reading
the bags and rendering (figures, markdown); the numbers come from umm_bringup.analysis.

    python -m umm_bringup.report bags/paper_sine_pid bags/paper_circle_acd ... --out report/

Per bag: tool error eps(t) = |p_tool(t) - p*(t)|, with p_tool from /sim/ground_truth (the true
plant) or, without it (real drives), forward kinematics of /joint_states with the arm model
copied into the bag's inputs/; p*(t) from /reference_path (nav_msgs/Path with stamps, cubic
interpolation). Observer: /observer/disturbance (ip D^, N m output shaft) against the true D
reconstructed from /sim/ground_truth (the plant's friction minus the nominal eq. 1 friction
kv alpha' + Mfr sign(alpha'), plus the arm-load error of the computed P from /idp/torques), the
fault instant from the ground truth's kv/Mfr, the alarm episodes from the observer's /diagnostics.
Output: PNG figures and README.md with the tables (docs/launcher.md).
"""
from __future__ import annotations

import argparse
import math
import os
import re
import sys

import numpy as np
import yaml

from umm_common.config import safe_load
from umm_common.messages import permutation

from .bag import bag_files  # noqa: F401  (the one listing of a bag's files; report.bag_files for the callers)

from .analysis import (NRMS_GOAL, OBS_SKIP, SKIP, STAMP_TOL, RunData, alarm_levels, bag_latency,  # noqa: F401
                       detection_summary, error_stats, estimate_stats, fault_time, forward_kinematics, interpolate,
                       last_status, observer_stats, true_disturbance)

PAPER_MAX_MM = {"sine": {"pid": 32.0, "acd": 15.0, "acd_observer": 4.0},
                "circle": {"pid": 24.0, "acd": 12.0, "acd_observer": 3.0}}
from umm_common.modes import MODES as MODE_ORDER  # noqa: E402  (the one list of modes)
MODE_STYLE = {"pid": ("k", "pid (no compensator)"), "acd": ("g", "acd (computed P)"),
              "acd_observer": ("r", "acd_observer (P + observers)"),
              "acd_observer_ff": ("b", "acd_observer_ff (drive inverted along the reference)")}
TOPICS = ("/sim/ground_truth", "/reference_path", "/joint_states", "/drive_states", "/idp/torques",
          "/observer/disturbance", "/observer/diagnosis", "/diagnostics", "/drive_commands")


def stamp(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def _seconds(ns) -> np.ndarray:
    """Stamps in ns as s, the way :func:`stamp` computes them from sec and nanosec (bit for bit)."""
    ns = np.asarray(ns, dtype=np.int64)
    return (ns // 1_000_000_000).astype(float) + (ns % 1_000_000_000) * 1e-9


#: the per-step types, decoded by umm_bringup.cdr (~3 us a message against ~80 us for
#: mcap_ros2's generic decoder, which the other types keep)
_JOINT_STATE, _MULTI_ARRAY = "sensor_msgs/msg/JointState", "std_msgs/msg/Float64MultiArray"


def _file_messages(fh, topics):
    """(schema, channel, log_time, data) of one MCAP file's messages on ``topics``, in file
    order: an indexed file's chunks through umm_bringup.bag.chunk_messages, a file without a
    chunk index (a recorder that was killed) through mcap's reader."""
    from mcap.reader import make_reader

    from .bag import chunk_messages
    reader = make_reader(fh)
    summary = reader.get_summary()
    if summary is None or not summary.chunk_indexes:
        for schema, channel, m in reader.iter_messages(topics=list(topics), log_time_order=False):
            yield schema, channel, m.log_time, m.data
        return
    wanted = {cid: (summary.schemas.get(ch.schema_id), ch) for cid, ch in summary.channels.items()
              if ch.topic in topics}
    for cid, log_time, _publish, data in chunk_messages(fh, summary, set(wanted)):
        schema, channel = wanted[cid]
        yield schema, channel, log_time, data


def read_messages(directory: str, topics) -> tuple[dict, dict]:
    """The bag's messages on ``topics``, per topic in log-time order (as recorded: the order
    of arrival), and their log times (s). JointState as (stamp_ns, names, position, velocity,
    effort), Float64MultiArray as (labels, data) (umm_bringup.cdr; a message that does not
    decode falls back to the generic decoder); any other type as mcap_ros2 decodes it."""
    from mcap_ros2.decoder import DecoderFactory

    from .cdr import CdrError, JointStateDecoder, decode_float64_multi_array
    rec = {t: [] for t in topics}
    log = {t: [] for t in topics}
    for f in bag_files(directory):
        js_decoders, generic, factory = {}, {}, DecoderFactory()     # (ids are per file)
        file_rec = {t: [] for t in topics}
        file_log = {t: [] for t in topics}
        with open(f, "rb") as fh:
            for schema, channel, log_time, data in _file_messages(fh, set(topics)):
                name = schema.name if schema is not None else ""
                value = None
                try:
                    if name == _JOINT_STATE:
                        dec = js_decoders.get(channel.id) or js_decoders.setdefault(channel.id, JointStateDecoder())
                        value = dec.decode(data)
                    elif name == _MULTI_ARRAY:
                        value = decode_float64_multi_array(data)
                except CdrError:
                    value = None
                if value is None:
                    dec = generic.get(channel.id)
                    if dec is None:
                        dec = factory.decoder_for(channel.message_encoding, schema) if schema is not None else None
                        if dec is None:
                            raise ValueError(f"{f}: {channel.topic}: no decoder for its messages (encoding "
                                             f"{channel.message_encoding!r}, schema "
                                             f"{'none' if schema is None else repr(schema.encoding)})")
                        generic[channel.id] = dec
                    value = dec(data)
                    if name == _JOINT_STATE:
                        value = (value.header.stamp.sec * 1_000_000_000 + value.header.stamp.nanosec,
                                 tuple(value.name), *(np.asarray(getattr(value, k), dtype=float)
                                                      for k in ("position", "velocity", "effort")))
                    elif name == _MULTI_ARRAY:
                        value = ([d.label for d in value.layout.dim], np.asarray(value.data, dtype=float))
                file_rec[channel.topic].append(value)
                file_log[channel.topic].append(log_time)
        for t in topics:              # per file in log-time order (a stepped clock), files in turn
            times = np.asarray(file_log[t], dtype=np.int64)
            if times.size > 1 and np.any(np.diff(times) < 0):
                order = np.argsort(times, kind="stable")
                file_rec[t] = [file_rec[t][i] for i in order]
                times = times[order]
            rec[t] += file_rec[t]
            log[t].append(times)
    log = {t: np.concatenate(v) * 1e-9 if v else np.zeros(0) for t, v in log.items()}
    return rec, log


#: the per-step topics a lockstep run must reproduce to the bit, whatever the deployment
PER_STEP = ("/joint_states", "/sim/ground_truth", "/idp/torques", "/observer/disturbance", "/observer/diagnosis",
            "/observer/residual", "/drive_commands")


def _same(a, b) -> bool:
    """The same content bit for bit (arrays: dtype, shape and bytes, so -0.0 is not 0.0 and a
    NaN equals the same NaN)."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
    if isinstance(a, (tuple, list)):
        return isinstance(b, (tuple, list)) and len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return a == b


def compare_bags(a: str, b: str, topics=PER_STEP) -> dict:
    """Per topic, (messages in a, in b, index of the first message whose content differs, or
    None): two lockstep runs of one scenario and mode must give None everywhere with equal
    counts, in any deployment (the content: stamps, names and values, bit for bit)."""
    ra, _ = read_messages(a, topics)
    rb, _ = read_messages(b, topics)
    out = {}
    for t in topics:
        first = next((i for i, (x, y) in enumerate(zip(ra[t], rb[t])) if not _same(x, y)), None)
        if first is None and len(ra[t]) != len(rb[t]):
            first = min(len(ra[t]), len(rb[t]))
        out[t] = (len(ra[t]), len(rb[t]), first)
    return out


def launch_record(directory: str) -> dict:
    """The bag's launch.yaml (what ran: scenario, mode, timing, deployment, ...), {} without one."""
    lp = os.path.join(directory, "launch.yaml")
    if not os.path.isfile(lp):
        return {}
    with open(lp, encoding="utf-8") as f:
        return safe_load(f) or {}


def read_bag(directory: str, label: str | None = None) -> RunData:
    rec, log = read_messages(directory, TOPICS)
    launch = launch_record(directory)
    scenario = os.path.splitext(os.path.basename(launch.get("scenario", "")))[0]
    scenario = re.sub(r"(_[0-9.]+m?s)+$", "", scenario)     # paper_circle_4.2s_2ms: a derived copy
    if scenario not in ("paper_sine", "paper_circle") and os.path.isfile(launch.get("scenario", "")):
        try:                                               # a derived copy under another name: its own name
            scenario = str(safe_load(open(launch["scenario"], encoding="utf-8")).get("name") or scenario)
        except (OSError, yaml.YAMLError, AttributeError):
            pass
    path = launch.get("path") or {"paper_sine": "sine", "paper_circle": "circle"}.get(
        scenario, scenario or os.path.basename(directory))
    mode = launch.get("mode", "")
    label = label or (f"{path} {mode}".strip())
    if not rec["/reference_path"]:
        raise ValueError(f"{directory}: no /reference_path in the bag: nothing to compare the tool with")
    ref = rec["/reference_path"][-1]
    ref_t = np.array([p.header.stamp.sec + p.header.stamp.nanosec * 1e-9 for p in ref.poses])
    # a path stamped absolutely (reference_node start_time): its times on the states' clock
    absolute = bool(ref.header.stamp.sec or ref.header.stamp.nanosec)
    ref_p = np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z] for p in ref.poses])
    run = RunData(directory=directory, label=label, path=path, mode=mode, t=np.zeros(0), tool=np.zeros((0, 3)),
                  tool_source="", ref_t=ref_t, ref_p=ref_p, timing=launch.get("timing", "lockstep"),
                  deployment=launch.get("deployment", "separate processes"),
                  period=float(launch.get("period", 0.001)),
                  command_interface=launch.get("command_interface", "voltage"),
                  receive=log, counts={t: len(v) for t, v in rec.items()})
    if rec["/joint_states"]:
        run.joint_names = list(rec["/joint_states"][0][1])
    if rec["/sim/ground_truth"]:
        labels = rec["/sim/ground_truth"][0][0][0].split(",")
        data = np.array([m[1] for m in rec["/sim/ground_truth"]], dtype=float)
        run.truth = {lab: data[:, i] for i, lab in enumerate(labels)}
        run.t = run.truth["t"]
        run.tool = np.column_stack([run.truth["tool_x"], run.truth["tool_y"], run.truth["tool_z"]])
        run.tool_source = "ground_truth"
    elif rec["/joint_states"]:
        # a real drive stack: no ground truth; the tool from the measured joints (Pinocchio, the
        # URDF recorded with the run), on the states' clock (real time: from the first state)
        arm = arm_from_inputs(directory)
        t = _seconds([m[0] for m in rec["/joint_states"]])
        run.t = t - t[0] if run.timing == "realtime" else t
        run.tool = forward_kinematics(arm, np.array([_ordered(m, arm.joint_names) for m in rec["/joint_states"]]))
        run.tool_source = "forward_kinematics"
    else:
        raise ValueError(f"{directory}: neither /sim/ground_truth nor /joint_states: no tool position")
    # real time: stamps are wall time; the plant's t (ground truth) counts from the first state
    origin = 0.0
    if run.timing == "realtime" and rec["/joint_states"]:
        origin = float(_seconds([rec["/joint_states"][0][0]])[0])
    if absolute:
        run.ref_t = ref_t - origin
    # the observer's diagnosis estimate (docs/observer.md, "Noise") where the bag has it, else the
    # control estimate (bags of before the diagnosis observer)
    run.d_hat_control = _shift(_joint_series(rec["/observer/disturbance"], "effort", run.joint_names), origin)
    diag = rec["/observer/diagnosis"]
    run.d_hat = _shift(_joint_series(diag, "effort", run.joint_names), origin) if diag else run.d_hat_control
    run.drive_states = _shift(_joint_series(rec["/drive_states"], "velocity", run.joint_names), origin)
    run.idp = _shift(_joint_series(rec["/idp/torques"], "effort", run.joint_names), origin)
    for m in rec["/diagnostics"]:
        for st in m.status:
            level = st.level if isinstance(st.level, int) else int.from_bytes(bytes(st.level), "little")
            run.diagnostics.append((stamp(m) - origin, st.name, level, st.message,
                                    {kv.key: kv.value for kv in st.values}))
    nominal = nominal_drives(directory, run.joint_names)
    if nominal is not None:
        run.ip, run.nominal = nominal
    return run


def _shift(series, origin: float):
    """A (t, values) series with its times counted from ``origin`` (s)."""
    if series is None or origin == 0.0:
        return series
    return series[0] - origin, series[1]


def _ordered(msg, names):
    """The positions of a decoded JointState (read_messages) in ``names`` order
    (umm_common.messages.permutation)."""
    perm = permutation(list(msg[1]), list(names))
    q = np.asarray(msg[2], dtype=float)
    return q if perm is None else q[perm]


_FIELDS = {"position": 2, "velocity": 3, "effort": 4}


def _joint_series(msgs, fld, names):
    """(t, values in ``names`` order) of decoded JointStates' field ``fld``; ValueError when a
    message lacks one of the joints."""
    if not msgs or not names:
        return None
    i, where = _FIELDS[fld], {}
    vals = np.empty((len(msgs), len(names)))
    for k, m in enumerate(msgs):
        idx = where.get(m[1])
        if idx is None:
            idx = where[m[1]] = [list(m[1]).index(j) for j in names]
        vals[k] = m[i][idx]
    return _seconds([m[0] for m in msgs]), vals


def _inputs(directory: str, section: str):
    """The scenario copied into the bag (inputs/), for the arm and drive files, or None."""
    from umm_common.config import load_yaml
    d = os.path.join(directory, "inputs")
    if not os.path.isdir(d):
        return None
    for f in sorted(os.listdir(d)):
        if f.endswith(".yaml"):
            try:
                data = load_yaml(os.path.join(d, f))
            except Exception:
                continue
            if "duration" in data and section in data:
                return d, data
    return None


def arm_from_inputs(directory: str):
    from umm_dynamics import load_arm
    found = _inputs(directory, "arm")
    if found is None:
        raise ValueError(f"{directory}: no /sim/ground_truth and no arm model in inputs/ for forward kinematics")
    d, data = found
    return load_arm(os.path.join(d, os.path.basename(data["arm"]["urdf"])),
                    os.path.join(d, os.path.basename(data["arm"]["hydro"])))


def nominal_drives(directory: str, joint_names):
    """(ip, Drives) of the nominal drive model copied into inputs/, or None."""
    from umm_dynamics import load_drives
    found = _inputs(directory, "drives")
    if found is None or not joint_names:
        return None
    d, data = found
    try:
        drives = load_drives(os.path.join(d, os.path.basename(data["drives"])), joint_names)
    except Exception:
        return None
    return np.asarray(drives.ip, dtype=float), drives


def figures(runs: list, out: str) -> list:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    made = []
    paths = [p for p in ("sine", "circle") if any(r.path == p for r in runs)] + \
        sorted({r.path for r in runs} - {"sine", "circle"})
    # Fig. 3: the paths (reference and the best mode's tool)
    fig, axes = plt.subplots(1, len(paths), figsize=(5.5 * len(paths), 4.8), squeeze=False)
    for ax, p in zip(axes[0], paths):
        rs = [r for r in runs if r.path == p]
        ax.plot(rs[0].ref_p[:, 0], rs[0].ref_p[:, 1], "k--", lw=1.2, label="reference p*(t)")
        for r in sorted(rs, key=_mode_key):
            c, lab = MODE_STYLE.get(r.mode, ("m", r.mode))
            ax.plot(r.tool[:, 0], r.tool[:, 1], c, lw=0.8, alpha=0.8, label=f"tool, {r.mode}")
        ax.set_xlabel("x, m"), ax.set_ylabel("y, m"), ax.set_title(f"{p}: tool path (z = {rs[0].ref_p[0, 2]:.2f} m)")
        ax.axis("equal"), ax.grid(True, alpha=0.3), ax.legend(fontsize=7)
    fig.tight_layout()
    made.append(_save(fig, out, "fig3_paths.png"))
    # Fig. 4 / Fig. 5: tool error vs time, all modes on one axis per path
    for p in paths:
        fig, ax = plt.subplots(figsize=(8, 4.2))
        for r in sorted((r for r in runs if r.path == p), key=_mode_key):
            c, lab = MODE_STYLE.get(r.mode, ("m", r.mode))
            ax.plot(r.t, 1e3 * r.error(), c, lw=1.0, label=lab)
        tf = next((fault_time(r) for r in runs if r.path == p and fault_time(r) is not None), None)
        if tf is not None:
            ax.axvline(tf, color="0.4", ls=":", lw=1, label=f"friction rise at {tf:.2f} s")
        ax.set_xlabel("t, s"), ax.set_ylabel("tool error, mm")
        name = {"sine": "fig4_sine_error.png", "circle": "fig5_circle_error.png"}.get(p, f"error_{p}.png")
        ax.set_title(f"{p}: tool error |p_tool - p*| "
                     f"({'Fig. 4' if p == 'sine' else 'Fig. 5' if p == 'circle' else ''})")
        ax.grid(True, alpha=0.3), ax.legend(fontsize=8)
        fig.tight_layout()
        made.append(_save(fig, out, name))
    # observers: estimate vs truth with the fault instant
    for p in paths:
        r = next((r for r in runs if r.path == p and r.mode == "acd_observer"), None) or \
            next((r for r in runs if r.path == p and r.d_hat is not None), None)
        truth = true_disturbance(r) if r is not None else None
        if r is None or r.d_hat is None:
            continue
        n = len(r.joint_names)
        fig, axes = plt.subplots(n, 1, figsize=(8, 2.3 * n), sharex=True, squeeze=False)
        tf = fault_time(r)
        for j, ax in enumerate(axes[:, 0]):
            if truth is not None:       # a real drive stack has no ground truth: the estimate alone
                ax.plot(truth[0], truth[1][:, j], "k", lw=1.0, label="true ip D (ground truth)")
            ax.plot(r.d_hat[0], r.d_hat[1][:, j], "r", lw=0.8, alpha=0.8, label="observer ip D^")
            if tf is not None:
                ax.axvline(tf, color="0.4", ls=":", lw=1, label=f"fault at {tf:.2f} s")
            ax.set_ylabel(f"{r.joint_names[j]}, N m"), ax.grid(True, alpha=0.3)
        axes[0, 0].legend(fontsize=7, loc="upper left")
        axes[0, 0].set_title(f"{p}, {r.mode}: observers' disturbance estimates "
                             + ("vs ground truth" if truth is not None else "(no ground truth in the bag)"))
        axes[-1, 0].set_xlabel("t, s")
        fig.tight_layout()
        made.append(_save(fig, out, f"observer_{p}.png"))
    plt.close("all")
    return made


def _latency(det: dict, fault_t: float | None) -> str:
    """The detection cell: latency from the fault instant to the first rising edge at or after it,
    or that the joint was already flagged at the fault (by a false alarm), never a negative time."""
    if fault_t is None:
        return "no fault in the run"
    if det["flagged_at_fault"]:
        text = f"already flagged (false alarm at {det['flagged_since']:.3f} s)"
        if det["latency"] is not None:
            text += f"; cleared, raised again after {1e3 * det['latency']:.0f} ms"
        return text
    if det["latency"] is None:
        return "not detected"
    return f"{1e3 * det['latency']:.0f} ms"


def _false_alarms(det: dict) -> str:
    n = det["false_alarms"]
    if not n:
        return "0"
    before = det["rising_edges"][:n]
    return f"{n} (at " + ", ".join(f"{t:.3f}" for t in before[:3]) + (" ..." if n > 3 else "") + " s)"


def _mode_key(r):
    return MODE_ORDER.index(r.mode) if r.mode in MODE_ORDER else len(MODE_ORDER)


def _save(fig, out, name):
    path = os.path.join(out, name)
    fig.savefig(path, dpi=110)
    return path


def _order(runs: list):
    paths = [p for p in ("sine", "circle") if any(r.path == p for r in runs)] + \
        sorted({r.path for r in runs} - {"sine", "circle"})
    modes = [m for m in MODE_ORDER if any(r.mode == m for r in runs)] + \
        sorted({r.mode for r in runs} - set(MODE_ORDER))
    return paths, modes


def error_table(runs: list) -> list:
    """Markdown lines: max / RMS tool error per path and mode, the paper's maxima in brackets."""
    paths, modes = _order(runs)
    lines = ["| path | " + " | ".join(f"{m} max / RMS, mm" for m in modes) + " |",
             "|---|" + "---|" * len(modes)]
    for p in paths:
        cells = []
        for m in modes:
            r = next((r for r in runs if r.path == p and r.mode == m), None)
            if r is None:
                cells.append("-")
                continue
            s = error_stats(r)
            paper = PAPER_MAX_MM.get(p, {}).get(m)
            cells.append(f"{s['max_mm']:.1f} / {s['rms_mm']:.1f}" + (f" ({paper:g})" if paper else ""))
        lines.append(f"| {p} | " + " | ".join(cells) + " |")
    return lines


def realtime_table(runs: list) -> list:
    """Markdown lines for the real-time runs: tool error, latency (bag and simulator), missed
    periods, the age of P and D^ the controller used, messages lost per topic."""
    rt = [r for r in runs if r.timing == "realtime"]
    if not rt:
        return []
    lines = ["| path | mode | deployment, period | tool error max / RMS, mm | latency p50 / p99 / max, ms "
             "(bag) | latency p50 / p99 / max, ms (sim) | missed periods | P, D^ age p99, ms | states with a P, D^ "
             "| lost in the bag |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in sorted(rt, key=lambda r: (r.path, _mode_key(r))):
        s = error_stats(r)
        lat = 1e3 * bag_latency(r)
        bag = (f"{np.percentile(lat, 50):.2f} / {np.percentile(lat, 99):.2f} / {lat.max():.2f}"
               if lat.size else "-")
        sim = last_status(r, "sim_node: drives")
        ctl = last_status(r, "controller_node: control")
        steps = int(sim.get("steps", 0) or 0)
        missed = int(sim.get("missed_periods", 0) or 0)
        states = steps + 1 - missed
        # the simulator's own topics must hold every published state; idp and observer answer the
        # freshest state only (keep-last-1), so fewer P and D^ than states is by design
        lost = [f"{t} {states - r.counts.get(t, 0)}" for t in ("/joint_states", "/sim/ground_truth")
                if r.counts.get(t, 0) < states]
        answered = ", ".join(f"{100.0 * r.counts.get(t, 0) / max(states, 1):.0f} %"
                             for t in ("/idp/torques", "/observer/disturbance"))
        lines.append(
            f"| {r.path} | {r.mode} | {r.deployment}, {1e3 * r.period:g} ms | {s['max_mm']:.1f} / {s['rms_mm']:.1f} | "
            f"{bag} | {sim.get('latency_p50_ms', '-')} / {sim.get('latency_p99_ms', '-')} / "
            f"{sim.get('latency_max_ms', '-')} | {missed} of {steps} ({100.0 * missed / max(steps, 1):.1f} %) | "
            f"{ctl.get('P_age_p99_ms', '-')}, {ctl.get('D_age_p99_ms', '-')} | {answered} | "
            f"{', '.join(lost) or 'none'} |")
    return lines


def main_lockstep(runs: list) -> list:
    """The lockstep runs of the main tables: per (path, mode) the one at the shortest control
    period (the scenario's own); the others belong to the period sweep."""
    best = {}
    for r in runs:
        if r.timing != "realtime" and r.command_interface == "voltage":
            k = (r.path, r.mode)
            if k not in best or r.period < best[k].period:
                best[k] = r
    return [r for r in runs if r.timing != "realtime" and best.get((r.path, r.mode)) is r]


INTERFACES = ("voltage", "current", "effort")


def interface_table(runs: list) -> list:
    """Markdown lines: the lockstep runs at the scenario's period per command interface (the
    paper's voltage, an amplifier in current mode commanded in A or N m): max / RMS tool error
    per mode, and whether the paper's ordering pid > acd > acd_observer holds on RMS."""
    lock = [r for r in runs if r.timing != "realtime"]
    main = {(r.path, r.mode): r.period for r in main_lockstep(runs)}
    lock = [r for r in lock if main.get((r.path, r.mode), r.period) == r.period]
    if len({r.command_interface for r in lock}) < 2:
        return []
    paths, modes = _order(lock)
    lines = ["| path | command interface | " + " | ".join(f"{m} max / RMS, mm" for m in modes)
             + " | pid > acd > acd_observer (RMS) |", "|---|---|" + "---|" * (len(modes) + 1)]
    for p in paths:
        for iface in INTERFACES:
            rs = {r.mode: r for r in lock if r.path == p and r.command_interface == iface}
            if not rs:
                continue
            stats = {m: error_stats(r) for m, r in rs.items()}
            cells = [f"{stats[m]['max_mm']:.1f} / {stats[m]['rms_mm']:.1f}" if m in stats else "-" for m in modes]
            chain = [stats[m]["rms_mm"] for m in ("pid", "acd", "acd_observer") if m in stats]
            order = ("yes" if all(a > b for a, b in zip(chain, chain[1:])) else "**no**") if len(chain) == 3 else "-"
            lines.append(f"| {p} | {iface} | " + " | ".join(cells) + f" | {order} |")
    return lines


def sweep_table(runs: list) -> list:
    """Markdown lines: tool error and the worst observer NRMS against the control period, per
    timing and deployment, for every (path, mode) run at more than one period or timing."""
    groups = {}
    for r in runs:
        if r.command_interface == "voltage":
            groups.setdefault((r.path, r.mode), []).append(r)
    lines = []
    for (path, mode), rs in groups.items():
        periods = sorted({r.period for r in rs})
        # lockstep is deterministic whatever the deployment: one row, whichever ran each period
        kinds = sorted({(r.timing, "" if r.timing == "lockstep" else r.deployment) for r in rs},
                       key=lambda k: (k[0] != "lockstep", k[1]))
        if len(periods) < 2:
            continue
        lines += [f"{path}, {mode}: tool error max / RMS, mm; worst observer NRMS", "",
                  "| timing, deployment | " + " | ".join(f"{1e3 * p:g} ms" for p in periods) + " |",
                  "|---|" + "---|" * len(periods)]
        for timing, dep in kinds:
            cells = []
            for p in periods:
                r = next((r for r in rs if r.timing == timing and r.period == p
                          and (timing == "lockstep" or r.deployment == dep)), None)
                if r is None:
                    cells.append("-")
                    continue
                s = error_stats(r)
                obs = observer_stats(r)
                nrms = f", {100 * float(np.nanmax(obs['nrms'])):.1f} %" if obs is not None else ""
                cells.append(f"{s['max_mm']:.2f} / {s['rms_mm']:.2f}{nrms}")
            label = "lockstep (deterministic: any deployment)" if timing == "lockstep" else f"real time, {dep}"
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
        lines.append("")
    return lines


def observer_table(runs: list) -> list:
    """Markdown lines per joint of the runs with the observers in the loop: issue 4's accuracy
    (normalised RMS error over t >= OBS_SKIP against NRMS_GOAL, with the RMS and max behind it)
    and detection (false alarms before the fault, latency after it)."""
    paths, _ = _order(runs)
    rows = []
    for r in sorted(runs, key=lambda r: (paths.index(r.path) if r.path in paths else 99, _mode_key(r))):
        st = observer_stats(r)
        if st is None or r.mode not in ("acd_observer", "acd_observer_ff"):
            continue
        for j, name in enumerate(r.joint_names):
            det = st["detections"][name]
            nrms = st["nrms"][j]
            mark = "-" if not math.isfinite(nrms) else ("pass" if nrms <= NRMS_GOAL else "**miss**")
            rows.append(f"| {r.path} | {r.mode} | {name} | {100.0 * nrms:.1f} % | {mark} | "
                        f"{st['rms_true'][j]:.3f} | {st['rms_err'][j]:.3f} | {st['max_err'][j]:.3f} "
                        f"({st['t_max_err'][j]:.3f} s) | {_false_alarms(det)} | {_latency(det, st['fault_time'])} |")
    if not rows:
        return []
    return [f"| path | mode | joint | NRMS error | <= {100 * NRMS_GOAL:g} % | RMS true ip D, N m | RMS error, N m "
            "| max error, N m (at t) | false alarms before the fault | detection latency |",
            "|---|---|---|---|---|---|---|---|---|---|"] + rows


def estimate_table(runs: list) -> list:
    """Markdown lines per joint of the runs with /observer/disturbance but no /sim/ground_truth
    (real drives, or a bag without it): the estimate alone (nothing to score it against, so no
    NRMS) and the alarm episodes of the detector."""
    paths, _ = _order(runs)
    rows = []
    for r in sorted(runs, key=lambda r: (paths.index(r.path) if r.path in paths else 99, _mode_key(r))):
        if r.truth is not None:
            continue
        st = estimate_stats(r)
        if st is None:
            continue
        for j, name in enumerate(r.joint_names):
            edges = st["alarms"][name]
            alarms = ("none" if not edges else f"{len(edges)} (at " + ", ".join(f"{t:.3f}" for t in edges[:3])
                      + (" ..." if len(edges) > 3 else "") + " s)")
            rows.append(f"| {r.path} | {r.mode} | {name} | {st['rms'][j]:.3f} | {st['max'][j]:.3f} "
                        f"({st['t_max'][j]:.3f} s) | {alarms} |")
    if not rows:
        return []
    return ["| path | mode | joint | RMS ip D^, N m | max abs ip D^, N m (at t) | alarm episodes |",
            "|---|---|---|---|---|---|"] + rows


def markdown(runs: list, pictures: list, extra_lines: list | None = None) -> str:
    lines = ["# umm: the paper's experiment (section 6), reproduced from the bags", ""]
    lines += ["Generated by `umm_bringup.report` from the recorded bags only (`bags/<run>/`).",
              f"Tool error eps(t) = |p_tool(t) - p*(t)|; max and RMS over t >= {SKIP} s (after transients);",
              "paper values (max) in brackets.", ""]
    lock = main_lockstep(runs)
    lines += error_table(lock) + [""]
    rt = realtime_table(runs)
    if rt:
        lines += ["## Real time", "",
                  "The plant integrated against the wall clock (sim_node `mode: realtime`, the other nodes",
                  "`timing: realtime`, no /clock); latency = state published to the command in.", ""] + rt + [""]
    it = interface_table(runs)
    if it:
        lines += ["## Command interfaces", "",
                  "Lockstep, the scenario's period: the paper's armature voltage, or an amplifier in current mode",
                  "commanded in A (`command_interface: current`) or output-shaft N m (`effort`), docs/controller.md.",
                  ""] + it + [""]
    sw = sweep_table(runs)
    if sw:
        lines += ["## Against the control period", ""] + sw
    runs = lock
    src = sorted({r.tool_source for r in runs})
    lines.append(f"Tool position source: {', '.join(src)}; reference: /reference_path (cubic interpolation).")
    lines.append("")
    obs = observer_table(runs)
    if obs:
        tf = next((fault_time(r) for r in runs if fault_time(r) is not None), None)
        lines += ["## Observers", "",
                  "Estimate ip D^ (/observer/diagnosis, the diagnosis observer; /observer/disturbance in older bags)",
                  "against the true ip D reconstructed from /sim/ground_truth:",
                  "the plant's friction minus the nominal model's kv alpha' + Mfr sign(alpha') (NOTES.md eq. 1), plus",
                  "the error of the computed P of /idp/torques; N m on the output shaft,",
                  f"over t >= {OBS_SKIP:g} s (after the first {1e3 * OBS_SKIP:.0f} ms).",
                  f"NRMS error = RMS(ip D^ - ip D) / RMS(ip D) per joint, goal <= {100 * NRMS_GOAL:g} % (issue 4).",
                  "Detection from the joint's `observer_node: <joint>` statuses on /diagnostics; an alarm episode",
                  "starts at a rising edge OK -> WARN/ERROR. False alarms: episodes starting before the fault",
                  "instant" + (f" (t = {tf:.3f} s, the friction rise)" if tf is not None else "")
                  + "; latency: from the fault instant to the first rising edge at or after it;",
                  "\"already flagged\" when a false alarm is still in force at the fault instant.", ""] + obs + [""]
    est = estimate_table(runs)
    if est:
        lines += ["## Observers without ground truth", "",
                  "Bags without /sim/ground_truth (real drives): the estimate ip D^ (/observer/disturbance, N m on the",
                  f"output shaft, over t >= {OBS_SKIP:g} s) and the alarm episodes (rising edges OK -> WARN/ERROR of",
                  "`observer_node: <joint>` on /diagnostics); without the truth there is no NRMS and no fault instant.",
                  ""] + est + [""]
    lines += ["## Figures", ""]
    for pic in pictures:
        lines.append(f"![{os.path.basename(pic)}]({os.path.basename(pic)})")
        lines.append("")
    lines += ["## Runs", "", "| run | bag | samples | tool source |", "|---|---|---|---|"]
    for r in runs:
        lines.append(f"| {r.label} | `{r.directory}` | {len(r.t)} | {r.tool_source} |")
    lines.append("")
    lines += list(extra_lines or [])
    return "\n".join(lines) + "\n"


def write_report(bags: list, out: str, extra_lines: list | None = None, log=print) -> str:
    os.makedirs(out, exist_ok=True)
    runs = []
    for b in bags:
        runs.append(read_bag(b))
        log(f"[report] read {b}: {len(runs[-1].t)} states")
    pics = figures(main_lockstep(runs), out)
    text = markdown(runs, pics, extra_lines)
    path = os.path.join(out, "README.md")
    with open(path, "w", encoding="utf-8") as f:
        f.write(text)
    log(f"[report] {path} and {len(pics)} figures")
    return runs, pics


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="umm_bringup.report", description="report from bags only")
    ap.add_argument("bags", nargs="+", help="bag directories")
    ap.add_argument("--out", default="report", help="output directory (default report/)")
    a = ap.parse_args(argv)
    try:
        write_report(a.bags, a.out)
    except FileNotFoundError as exc:
        print(f"umm_bringup.report: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
