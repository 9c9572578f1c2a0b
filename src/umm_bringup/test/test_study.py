"""The robustness study (umm_bringup.study): its points as scenario files read back by the scenario
loader against the numbers of issue 9, clear errors for an unknown axis or value, a failing point
that names itself while the rest are written, and the two executors (process pool, Dask
LocalCluster of two workers) giving the same numbers for the same points (lockstep is
deterministic: that equality is the check)."""
from pathlib import Path

import numpy as np
import pytest
import yaml

from umm_bringup import study as S
from umm_bringup.analysis import run_summary
from umm_common.config import ConfigError
from umm_scenario.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[3]


def point(axis, value, tmp_path, path="circle", mode="acd_observer_ff", duration=None, overrides=None):
    ov = S.AXES[axis].overrides(value) if overrides is None else overrides
    return S.Point(S.point_name(path, mode, axis, value), path, mode, axis, value, ov, duration,
                   str(tmp_path), str(ROOT))


# ------------------------------------------------------------------ the points' scenarios
def test_mismatch_fault_payload_points_are_the_paper_scenario_with_one_axis_moved(tmp_path):
    sc = load_scenario(S.derive_scenario(point("mismatch", 50, tmp_path)))
    assert sc.hydro_scale == {"drag": 1.5, "added_mass": 1.5, "added_inertia": 1.5, "buoyancy": 1.0}
    assert [(e.time, e.scale) for e in sc.events] == [(2.0, {"kv": 1.2, "Mfr": 1.2})]   # the paper's fault
    sc = load_scenario(S.derive_scenario(point("fault", 100, tmp_path)))
    assert [(e.time, e.joints, e.scale) for e in sc.events] == [(2.0, None, {"kv": 2.0, "Mfr": 2.0})]
    assert sc.hydro_scale["drag"] == pytest.approx(1.2)
    sc = load_scenario(S.derive_scenario(point("payload", 2, tmp_path)))
    assert sc.payload.mass == 2.0 and sc.payload.volume == 0.0
    sc = load_scenario(S.derive_scenario(point("payload", 0, tmp_path)))
    assert sc.payload is None


def test_noise_levels_are_issue_9s_nominal_sensors(tmp_path):
    # nominal (issue 9): a 4096-count rotor encoder through the 100:1 gear = 409600 counts per
    # output revolution, 0.4 A current noise; 3x: three times the noise and the quantum. Read in
    # either schema: explicit values, or the sensor model's nominal preset times its scale
    from umm_dynamics import load_drives
    ip = float(load_drives(str(ROOT / "config/paper_drives.yaml"), ["joint1", "joint2", "joint3"]).ip[0])
    assert ip == 100.0

    def effective(sensors):
        scale = getattr(sensors, "scale", 1.0)
        if scale == 0 or sensors.encoder_counts == 0:
            return 0.0, sensors.current_noise * scale
        per_output_rev = sensors.encoder_counts * (ip if getattr(sensors, "encoder_at", "output") == "rotor" else 1)
        return per_output_rev / scale, sensors.current_noise * scale

    sc = load_scenario(S.derive_scenario(point("noise", "nominal", tmp_path)))
    assert effective(sc.sensors) == pytest.approx((409600, 0.4))
    sc = load_scenario(S.derive_scenario(point("noise", "3x", tmp_path)))
    assert effective(sc.sensors) == pytest.approx((409600 / 3, 1.2), rel=1e-5)
    sc = load_scenario(S.derive_scenario(point("noise", "none", tmp_path)))
    assert effective(sc.sensors) == (0.0, 0.0)
    assert sc.sensors.seed == 1                                   # the scenario's seed is kept


def test_a_shorter_point_keeps_the_fault_and_its_files_resolve_from_anywhere(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    sc = load_scenario(S.derive_scenario(point("mismatch", 0, tmp_path, duration=3.0)))
    assert sc.steps == 3000 and [e.time for e in sc.events] == [2.0]
    assert Path(sc.arm_urdf) == ROOT / "config/paper_arm.urdf"


def test_default_plan_one_baseline_per_mode_and_every_other_value():
    points = S.plan(root=str(ROOT))
    per_mode = 1 + sum(len(a.values) - 1 for a in S.AXES.values())
    assert len(points) == per_mode * len(S.STUDY_PATHS) * len(S.STUDY_MODES)
    assert len({p.name for p in points}) == len(points)
    base = [p for p in points if p.axis == "baseline"]
    assert len(base) == len(S.STUDY_MODES) and all(p.overrides == {} for p in base)
    assert all(p.duration == S.STUDY_DURATION or p.duration is None for p in points)
    # --values adds its axis, a repeated value is one point, the baseline value is the baseline point
    pts = S.plan(modes=["acd_observer"], axes=["noise"], values=S.parse_values(["payload=0,1,1,4"]), root=str(ROOT))
    assert [(p.axis, p.value) for p in pts] == [("baseline", None), ("noise", "nominal"), ("noise", "3x"),
                                                ("payload", 1), ("payload", 4)]


def test_unknown_axis_value_path_or_mode_is_a_clear_error_before_anything_runs():
    with pytest.raises(ConfigError, match=r"--axes: unknown axis 'friction' \(known: mismatch, fault"):
        S.plan(axes=["friction"], root=str(ROOT))
    with pytest.raises(ConfigError, match=r"--values noise: unknown noise level '5x' \(known: none, nominal, 3x\)"):
        S.parse_values(["noise=5x"])
    with pytest.raises(ConfigError, match=r"--values payload: must be a number .*, got 'heavy'"):
        S.parse_values(["payload=heavy"])
    with pytest.raises(ConfigError, match=r"--values latency: must be a whole number of control periods"):
        S.parse_values(["latency=1.5"])
    with pytest.raises(ConfigError, match=r"--values: unknown axis 'drag'"):
        S.parse_values(["drag=1"])
    with pytest.raises(ConfigError, match=r"--values: expected AXIS=V1,V2"):
        S.parse_values(["payload"])
    with pytest.raises(ConfigError, match=r"--modes: .* must be one of acd_observer, acd_observer_ff, got 'pid'"):
        S.plan(modes=["pid"], root=str(ROOT))
    with pytest.raises(ConfigError, match=r"--paths: unknown path 'square'"):
        S.plan(paths=["square"], root=str(ROOT))
    assert S.main(["--axes", "friction", "--bags", "/nonexistent/never"]) == 2


def test_a_bad_override_is_a_config_error_naming_the_point_file_and_field(tmp_path):
    bad = point("mismatch", -150, tmp_path)
    with pytest.raises(ConfigError) as exc:
        S.derive_scenario(bad)
    assert exc.value.file.endswith(f"scenarios/{bad.name}.yaml")
    assert exc.value.field == "plant.hydro_scale.drag" and "-0.5" in exc.value.message
    res = S.run_point(bad)             # in a worker: never raises, names itself
    assert res["error"].startswith(f"{bad.name}: ") and "plant.hydro_scale.drag" in res["error"]
    with pytest.raises(ConfigError, match=r"events\.3: no list entry '3'"):
        S.derive_scenario(point("fault", 0, tmp_path, overrides={"events.3.scale": {"kv": 1.0}}))


def test_the_latency_axis_waits_for_the_sensor_models_key(tmp_path):
    pts = [p for p in S.plan(modes=["acd_observer"], axes=["latency"], bags=str(tmp_path), root=str(ROOT))
           if p.axis == "latency"]
    assert [p.value for p in pts] == [1, 2] and all(p.overrides == {S.LATENCY_KEY: p.value} for p in pts)
    skipped = S.skipped_axes(pts)
    try:
        load_scenario(S.derive_scenario(pts[0]))
        knows = True
    except ConfigError:
        knows = False
    if knows:
        assert skipped == {}
    else:
        assert S.LATENCY_KEY in skipped["latency"] and "unknown key" in skipped["latency"]
    lines = S.table([_result(S.plan(axes=[], root=str(ROOT))[0], 1.0)], {"latency": "no key yet"})
    rows = [ln for ln in lines if ln.startswith("| latency |")]
    assert len(rows) == 3 and "skipped" in rows[1] and "skipped" in rows[2]
    assert "Axis latency skipped: no key yet." in lines


def _result(p, max_mm, **kw):
    r = {"name": p.name, "path": p.path, "mode": p.mode, "axis": p.axis, "value": p.value, "error": None,
         "max_mm": max_mm, "rms_mm": max_mm / 2, "nrms_worst": 0.05, "nrms": [0.05], "false_alarms": 0,
         "latency_worst_s": 0.08, "undetected": 0, "fault_time": 2.0, "timeouts": 0, "gaps": []}
    r.update(kw)
    return r


def test_table_names_a_failed_point_and_still_shows_the_rest(tmp_path):
    pts = S.plan(modes=["acd_observer_ff"], axes=["payload"], root=str(ROOT))
    base, one, two = pts
    results = [_result(base, 0.71), _result(one, 1.25), S._failed(two, RuntimeError("sim_node died"))]
    lines = S.table(results)
    row = {ln.split("|")[2].strip(): ln for ln in lines if ln.startswith("| payload |")}
    assert "0.71 / 0.35" in row["**0 kg** (paper)"] and "5.0 %" in row["**0 kg** (paper)"]
    assert "1.25 / 0.62" in row["1 kg"] and "80 ms, 0" in row["1 kg"]
    assert "**failed**" in row["2 kg"]
    assert f"- {two.name}: RuntimeError: sim_node died" in lines
    md, png = S.write(results, {}, str(tmp_path))
    assert (tmp_path / "robustness.png").is_file() and png == str(tmp_path / "robustness.png")
    saved = yaml.safe_load((tmp_path / "robustness.yaml").read_text())["results"]
    assert [r["name"] for r in saved] == [p.name for p in pts]
    assert "**failed**" in (tmp_path / "robustness.md").read_text()


def test_run_summary_on_an_analytic_run():
    # tool 1 mm off the reference along x for t >= 0.5 s, 3 mm before (excluded): max = RMS = 1 mm
    from umm_bringup.analysis import RunData
    t = np.arange(0.0, 1.0 + 1e-9, 1e-3)
    ref = np.column_stack([t, np.zeros_like(t), np.zeros_like(t)])
    tool = ref + np.column_stack([np.where(t < 0.5, 3e-3, 1e-3), np.zeros_like(t), np.zeros_like(t)])
    run = RunData(directory="", label="", path="circle", mode="acd_observer", t=t, tool=tool,
                  tool_source="ground_truth", ref_t=t, ref_p=ref)
    s = run_summary(run)
    assert s["max_mm"] == pytest.approx(1.0, rel=1e-9) and s["rms_mm"] == pytest.approx(1.0, rel=1e-9)
    assert s["nrms_worst"] is None and s["fault_time"] is None     # no ground truth of D, no observer


# ------------------------------------------------------------------ both executors (ROS nodes)
@pytest.mark.slow
def test_process_pool_and_dask_local_cluster_give_the_same_study(tmp_path):
    pool_dir, dask_dir = tmp_path / "pool", tmp_path / "dask"

    def points(bags):
        base = S.Point("circle_acd_observer_ff_baseline", "circle", "acd_observer_ff", "baseline", None, {}, 0.6,
                       str(bags), str(ROOT))
        heavy = point("payload", 2, bags, duration=0.6)
        bad = point("mismatch", -150, bags, duration=0.6)
        return [base, heavy, bad]

    pool = S.run_points(points(pool_dir), workers=2, log=lambda *a: None)
    dask = S.run_points(points(dask_dir), workers=2, dask=True, log=lambda *a: None)
    for res in (pool, dask):
        assert [r["name"] for r in res] == [p.name for p in points(pool_dir)]
        assert res[0]["error"] is None and res[1]["error"] is None, (res[0]["error"], res[1]["error"])
        assert res[2]["error"].startswith("circle_acd_observer_ff_mismatch_-150: "), res[2]
        assert "plant.hydro_scale.drag" in res[2]["error"]
        for r in res[:2]:
            assert Path(r["bag"], "metadata.yaml").is_file() and r["timeouts"] == 0 and r["gaps"] == [], r
    keys = ("max_mm", "rms_mm", "nrms", "nrms_worst", "false_alarms", "latency_worst_s", "undetected")
    for a, b in zip(pool[:2], dask[:2]):
        assert {k: a[k] for k in keys} == {k: b[k] for k in keys}, (a, b)       # lockstep: bit for bit
    # the unknown 2 kg payload is felt: a larger tool error than the paper's scenario
    assert pool[1]["max_mm"] > pool[0]["max_mm"]
    lines, _png = S.write(pool, {}, str(pool_dir / "out"))
    text = "\n".join(lines)
    assert "**failed**" in text and "circle_acd_observer_ff_mismatch_-150:" in text
    assert "2 kg" in text and "**0 kg** (paper)" in text


def test_experiment_writes_the_readme_robustness_section_between_its_markers_only(tmp_path):
    import importlib.util
    spec = importlib.util.spec_from_file_location("experiment_script", ROOT / "scripts" / "experiment.py")
    exp = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(exp)
    png = tmp_path / "robustness.png"
    png.write_bytes(b"png")
    readme = tmp_path / "README.md"
    readme.write_text("# x\n<!-- robustness:begin -->\nold numbers\n<!-- robustness:end -->\n## after\n")
    exp.update_readme_robustness(str(readme), ["| a | b |"], str(png), str(tmp_path / "docs" / "figures"))
    text = readme.read_text()
    assert "old numbers" not in text and "| a | b |" in text and text.endswith("<!-- robustness:end -->\n## after\n")
    assert "![robustness.png](docs/figures/robustness.png)" in text
    assert (tmp_path / "docs" / "figures" / "robustness.png").read_bytes() == b"png"
    plain = tmp_path / "plain.md"
    plain.write_text("no markers\n")
    exp.update_readme_robustness(str(plain), ["| a |"], None, str(tmp_path / "f"))
    assert plain.read_text() == "no markers\n"
