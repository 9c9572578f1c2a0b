"""The sensor model (umm_sim.sensors) against hand-computed cases, and the scenario's sensors
section (umm_scenario.scenario.load_sensors): presets, scale, bad input."""
import math
import os

import numpy as np
import pytest
import yaml

from umm_common.config import ConfigError
from umm_scenario.scenario import SENSOR_PRESETS, Sensors, load_scenario
from umm_sim.sensors import SensorModel
from umm_sim.simulation import Simulation

from conftest import ROOT

IP = np.array([100.0, 100.0, 100.0])


def scenario_with(tmp_path, sensors):
    with open(os.path.join(ROOT, "config", "scenarios", "paper_sine.yaml")) as f:
        data = yaml.safe_load(f)
    data.update(duration=0.01, sensors=sensors, events=[])
    data["plant"]["initial_q"] = [0.1, 0.6, -1.0]
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(data))
    return load_scenario(str(path), root=ROOT)


def test_nominal_preset_is_the_documented_hardware(tmp_path):
    s = scenario_with(tmp_path, "nominal").sensors
    assert (s.encoder_counts, s.encoder_at, s.velocity) == (4096, "rotor", "difference")
    assert (s.current_noise, s.current_bias) == (0.4, 0.04)      # 1 % and 0.1 % of 40 A
    assert s.scale == 1.0 and s.latency == 0
    three = scenario_with(tmp_path, {"preset": "nominal", "scale": 3.0, "latency": 2}).sensors
    assert (three.scale, three.latency, three.current_noise) == (3.0, 2, 0.4)
    # the shipped paper scenarios: the nominal preset at scale 0 (one override gives 1 or 3)
    paper = load_scenario(os.path.join(ROOT, "config", "scenarios", "paper_circle.yaml"), root=ROOT).sensors
    assert paper.preset == "nominal" and paper.scale == 0.0 and paper.ideal


def test_rotor_encoder_quantum_and_differenced_velocity():
    """4096 counts at the rotor behind 100:1: output quantum 2 pi / 409600; velocity = counts
    moved x quantum / T (hand-computed)."""
    spec = Sensors(**SENSOR_PRESETS["nominal"] | {"current_noise": 0.0, "current_bias": 0.0})
    m = SensorModel(spec, 3, IP, 0.001)
    rq = 2 * math.pi / 4096                      # rotor quantum, rad
    q0 = np.array([0.0, 0.3, -1.0])
    speed = np.array([5.0, -20.0, 0.7])          # rotor rad/s, held for one period
    qa, va, _ = m.measure(q0, speed, np.zeros(3), 0)
    qb, vb, _ = m.measure(q0 + speed / IP * 0.001, speed, np.zeros(3), 1)
    np.testing.assert_allclose(qa * IP / rq, np.round(q0 * IP / rq), atol=1e-9)
    assert va.tolist() == [0.0, 0.0, 0.0]       # first state: at rest
    counts = np.round((q0 + speed / IP * 0.001) * IP / rq) - np.round(q0 * IP / rq)
    np.testing.assert_allclose(vb, counts * rq / 0.001, rtol=1e-9)
    assert np.all(np.abs(vb - speed) <= rq / 0.001 + 1e-9)        # within one count per period


def test_scale_multiplies_noise_bias_and_quantum():
    base = Sensors(seed=3, current_noise=0.4, current_bias=0.04, velocity_noise=1.0, encoder_counts=4096,
                   encoder_at="rotor")
    one, three = SensorModel(base, 3, IP), SensorModel(Sensors(**{**base.__dict__, "scale": 3.0}), 3, IP)
    assert three.resolution == pytest.approx(3 * one.resolution)
    I = np.full(3, 2.0)
    _, v1, i1 = one.measure(np.zeros(3), np.zeros(3), I, 0)
    _, v3, i3 = three.measure(np.zeros(3), np.zeros(3), I, 0)    # same seed: the same draws
    np.testing.assert_allclose(i3 - I, 3 * (i1 - I), rtol=1e-12)
    np.testing.assert_allclose(v3, 3 * v1, rtol=1e-12)
    zero = SensorModel(Sensors(**{**base.__dict__, "scale": 0.0}), 3, IP)
    q = np.array([0.1234567, 0.2, 0.3])
    qz, vz, iz = zero.measure(q, np.ones(3), I, 0)
    assert qz.tolist() == q.tolist() and vz.tolist() == [1.0] * 3 and iz.tolist() == I.tolist()


def test_bias_is_constant_and_noise_has_its_std():
    m = SensorModel(Sensors(seed=11, current_noise=0.4, current_bias=0.04), 3, IP)
    cur = np.array([m.measure(np.zeros(3), np.zeros(3), np.zeros(3), k)[2] for k in range(20000)])
    np.testing.assert_allclose(cur.mean(axis=0), 0.04, atol=4 * 0.4 / math.sqrt(20000))
    np.testing.assert_allclose(cur.std(axis=0), 0.4, rtol=0.03)


@pytest.mark.parametrize("latency", [0, 1, 2])
def test_latency_publishes_the_state_measured_k_periods_ago(latency):
    m = SensorModel(Sensors(latency=latency), 1, [100.0])
    out = [m.measure(np.array([0.01 * k]), np.array([float(k)]), np.zeros(1), k)[1][0] for k in range(6)]
    assert out == [float(max(k - latency, 0)) for k in range(6)]


def test_simulation_publishes_delayed_state_and_keeps_the_plant(tmp_path):
    sims = [Simulation(scenario_with(tmp_path, {"latency": lat})) for lat in (0, 2)]
    seen = [[], []]
    for sim, out in zip(sims, seen):
        sim.start([0.1, 0.6, -1.0])
        out.append(sim.measurement()["alpha_dot"])
        for _ in range(5):
            sim.step([1.0, -0.5, 0.2])
            out.append(sim.measurement()["alpha_dot"])
    assert np.array_equal(sims[0].plant.y, sims[1].plant.y)
    for k in range(6):
        np.testing.assert_array_equal(seen[1][k], seen[0][max(k - 2, 0)])


@pytest.mark.parametrize("sensors, field, what", [
    ({"noise": {"current": -0.1}}, "sensors.noise.current", "must be >= 0"),
    ({"noise": {"velocity": -1.0}}, "sensors.noise.velocity", "must be >= 0"),
    ({"velocity": "difference"}, "sensors.encoder_counts", "must be > 0 where quantization is requested"),
    ({"encoder_at": "rotor", "encoder_counts": 0}, "sensors.encoder_counts", "must be > 0"),
    ({"latency": -1}, "sensors.latency", "must be >= 0"),
    ({"preset": "nominal", "scale": -3.0}, "sensors.scale", "must be >= 0"),
    ({"preset": "great"}, "sensors.preset", "must be one of"),
    ({"encoder_at": "motor", "encoder_counts": 10}, "sensors.encoder_at", "must be one of"),
    ("superb", "sensors", "unknown preset"),
    ({"bias": {"voltage": 1.0}}, "sensors.bias.voltage", "unknown key"),
])
def test_bad_sensor_sections_name_file_and_field(tmp_path, sensors, field, what):
    with pytest.raises(ConfigError) as err:
        scenario_with(tmp_path, sensors)
    assert err.value.file.endswith("s.yaml") and err.value.field == field and what in err.value.message


from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

PROPS = settings(max_examples=40, deadline=None, derandomize=True, database=None,
                 suppress_health_check=[HealthCheck.too_slow])


@PROPS
@given(q0=st.floats(-10.0, 10.0), speeds=st.lists(st.floats(-300.0, 300.0), min_size=2, max_size=30),
       counts=st.integers(16, 1 << 20), scale=st.sampled_from([1.0, 0.5, 3.0]),
       at=st.sampled_from(["rotor", "output"]))
def test_encoder_within_half_a_count_and_differences_telescope(q0, speeds, counts, scale, at):
    """Conservation: the published angle is within half a quantum of the true one (no noise),
    and the differenced speeds integrate back exactly to the published angle change (sum of
    (alpha_m[k] - alpha_m[k-1]) / T times T), whatever the path. Bounds: |q0| <= 10 rad,
    rotor speeds <= 300 rad/s, 16 .. 2^20 counts, scale 0.5 .. 3."""
    spec = Sensors(encoder_counts=counts, encoder_at=at, velocity="difference", scale=scale)
    m = SensorModel(spec, 1, [100.0], 0.001)
    quantum = scale * 2 * math.pi / counts / (100.0 if at == "rotor" else 1.0)   # output rad
    q, qs, vs = q0, [], []
    for k, w in enumerate(speeds):
        qm, vm, _ = m.measure(np.array([q]), np.array([w]), np.zeros(1), k)
        assert abs(qm[0] - q) <= 0.5 * quantum * (1 + 1e-9) + 1e-12
        qs.append(qm[0])
        vs.append(vm[0])
        q += w / 100.0 * 0.001
    np.testing.assert_allclose(sum(vs[1:]) * 0.001 / 100.0, qs[-1] - qs[0], atol=1e-9 * (1 + abs(q0)))
