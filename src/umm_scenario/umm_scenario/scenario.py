"""Scenario files (config/scenarios/*.yaml): what one experiment run is. Schema: docs/scenarios.md.

Read by the simulator (plant mismatch, faults, payload, current, sensors), by the reference
node (the tool path) and by the launcher. Paths inside a scenario are relative to the
repository root (``UMM_ROOT``) or absolute.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from umm_common.config import Section, load_yaml, resolve_path
from umm_dynamics.drive import PARAMETERS as DRIVE_PARAMETERS

PATH_TYPES = ("sine", "circle", "waypoints")


@dataclass(frozen=True)
class Event:
    """At ``time`` (s), multiply the plant drives' parameters of ``joints`` (None = all)
    by ``scale`` (relative to nominal: a second event with kv 1.2 does not compound)."""

    time: float
    joints: tuple | None
    scale: dict


@dataclass(frozen=True)
class Payload:
    mass: float
    center: tuple = (0.0, 0.0, 0.0)   # in the tool frame, m
    volume: float = 0.0               # buoyant volume, m^3


#: where the encoder counts are
ENCODER_SIDES = ("output", "rotor")
#: velocity as published: the drive's own estimate (true speed + noise) or the difference of the
#: published (quantised, noisy) rotor angle over the time since the previous state
VELOCITY_SOURCES = ("measured", "difference")
#: the sensor presets (docs/sim.md, "Sensors": where every figure comes from)
SENSOR_PRESETS = {
    # perfect measurements (the paper's simulation)
    "none": dict(position_noise=0.0, velocity_noise=0.0, current_noise=0.0, current_bias=0.0,
                 encoder_counts=0, encoder_at="output", velocity="measured"),
    # a 12-bit (4096 counts/rev) incremental encoder on the motor shaft behind the 100:1 gear,
    # velocity by differencing it at the control rate, a Hall current sensor of +-40 A full
    # scale with 1 % of full scale noise (0.4 A std) and 0.1 % of full scale residual offset
    # after the power-up zero calibration (0.04 A)
    "nominal": dict(position_noise=0.0, velocity_noise=0.0, current_noise=0.4, current_bias=0.04,
                    encoder_counts=4096, encoder_at="rotor", velocity="difference"),
}


@dataclass(frozen=True)
class Sensors:
    """What the drive stack's sensors make of the plant state (docs/sim.md, "Sensors").

    ``scale`` multiplies every imperfection: the noise stds and the bias, and the encoder's
    quantum (counts / scale); scale 0 = perfect measurements (velocity then the true speed,
    whatever ``velocity`` says). ``latency`` (whole control periods, not scaled): the state
    published at step k is the one measured at step k - latency."""

    seed: int = 0
    position_noise: float = 0.0      # rad, std of output-shaft angle noise
    velocity_noise: float = 0.0      # rad/s, std of rotor speed noise
    current_noise: float = 0.0       # A, std of current noise
    current_bias: float = 0.0        # A, constant offset of the current measurement (every joint)
    encoder_counts: int = 0          # counts per revolution of the shaft encoder_at (0 = no quantization)
    encoder_at: str = "output"       # output | rotor
    velocity: str = "measured"       # measured | difference
    latency: int = 0                 # control periods between measuring and publishing
    scale: float = 1.0               # multiplier of every imperfection (0 = perfect)
    preset: str = "custom"           # the preset the values started from (none | nominal | custom)

    @property
    def ideal(self) -> bool:
        """No imperfection but (possibly) latency."""
        return self.scale == 0.0 or (self.position_noise == 0.0 and self.velocity_noise == 0.0
                                     and self.current_noise == 0.0 and self.current_bias == 0.0
                                     and self.encoder_counts == 0 and self.velocity == "measured")


@dataclass(frozen=True)
class Scenario:
    file: str
    name: str
    duration: float
    control_period: float
    arm_urdf: str
    arm_hydro: str
    drives: str
    path: dict                      # validated further by umm_controller.paths
    hydro_scale: dict
    payload: Payload | None
    current: np.ndarray
    initial_q: np.ndarray | None
    events: tuple = field(default_factory=tuple)
    sensors: Sensors = Sensors()

    @property
    def steps(self) -> int:
        return int(round(self.duration / self.control_period))


def load_scenario(path: str, root: str | None = None) -> Scenario:
    """Read and validate a scenario; every error is a ConfigError naming file and field."""
    data = load_yaml(path)
    s = Section(data, path)
    name = s.str("name")
    duration = s.float("duration", min=0.0, strict=True)
    dt = s.float("control_period", 0.001, min=0.0, strict=True)
    if dt > duration:
        raise s.error("control_period", f"must not exceed duration ({duration} s), got {dt}")
    ratio = duration / dt
    if abs(ratio - round(ratio)) > 1e-6:
        raise s.error("duration", f"must be a whole number of control periods ({dt} s), got {duration}")
    arm = s.section("arm", required=True)
    urdf = _existing(arm, "urdf", root)
    hydro = _existing(arm, "hydro", root)
    arm.done()
    drives = _existing(s, "drives", root)
    ps = s.section("path", required=True)
    ptype = ps.str("type", choices=PATH_TYPES)
    path_dict = dict(ps.data)
    path_dict["type"] = ptype
    plant = s.section("plant")
    hs = plant.section("hydro_scale")
    hydro_scale = {k: hs.float(k, 1.0, min=0.0) for k in ("drag", "added_mass", "added_inertia", "buoyancy")}
    hs.done()
    payload = None
    if plant.has("payload") and plant.data["payload"] is not None:
        pl = plant.section("payload")
        payload = Payload(mass=pl.float("mass", min=0.0), center=tuple(pl.vector("center", 3, [0.0, 0.0, 0.0])),
                          volume=pl.float("volume", 0.0, min=0.0))
        pl.done()
    else:
        plant.raw("payload", "")
    current = plant.vector("current", 3, [0.0, 0.0, 0.0])
    initial_q = None
    if plant.has("initial_q") and plant.data["initial_q"] is not None:
        initial_q = plant.vector("initial_q")
    else:
        plant.raw("initial_q", "")
    plant.done()
    events = []
    raw_events = s.list("events", [])
    for k, ev in enumerate(raw_events):
        es = Section(ev, path, f"events[{k}]")
        t = es.float("time", min=0.0)
        if t > duration:
            raise es.error("time", f"is after the end of the run ({duration} s)")
        joints = es.raw("joints", "all")
        if joints == "all":
            joints = None
        elif not (isinstance(joints, list) and all(isinstance(j, str) for j in joints)):
            raise es.error("joints", f"must be 'all' or a list of joint names, got {joints!r}")
        else:
            joints = tuple(joints)
        sc = es.section("scale", required=True)
        scale = {}
        for key in sc.keys():
            if key not in DRIVE_PARAMETERS:
                raise sc.error(key, f"unknown drive parameter (known: {', '.join(DRIVE_PARAMETERS)})")
            scale[key] = sc.float(key, min=0.0, strict=True)
        sc.done()
        es.done()
        events.append(Event(time=t, joints=joints, scale=scale))
    events.sort(key=lambda e: e.time)
    sensors = load_sensors(s)
    s.done()
    return Scenario(file=path, name=name, duration=duration, control_period=dt, arm_urdf=urdf,
                    arm_hydro=hydro, drives=drives, path=path_dict, hydro_scale=hydro_scale,
                    payload=payload, current=current, initial_q=initial_q, events=tuple(events),
                    sensors=sensors)


def load_sensors(s: Section) -> Sensors:
    """The ``sensors`` section of a scenario: a preset name (``sensors: nominal``), or a mapping
    with an optional ``preset`` whose values the other keys override (schema: docs/scenarios.md)."""
    raw = s.raw("sensors", {})
    if isinstance(raw, str):
        if raw not in SENSOR_PRESETS:
            raise s.error("sensors", f"unknown preset {raw!r} (known: {', '.join(SENSOR_PRESETS)})")
        return Sensors(preset=raw, **SENSOR_PRESETS[raw])
    se = s.section("sensors")
    preset = se.str("preset", "none", choices=tuple(SENSOR_PRESETS))
    base = SENSOR_PRESETS[preset]
    noise = se.section("noise")
    bias = se.section("bias")
    custom = any(se.has(k) for k in ("noise", "bias", "encoder_counts", "encoder_at", "velocity"))
    sensors = Sensors(seed=se.int("seed", 0, min=0),
                      position_noise=noise.float("position", base["position_noise"], min=0.0),
                      velocity_noise=noise.float("velocity", base["velocity_noise"], min=0.0),
                      current_noise=noise.float("current", base["current_noise"], min=0.0),
                      current_bias=bias.float("current", base["current_bias"]),
                      encoder_counts=se.int("encoder_counts", base["encoder_counts"], min=0),
                      encoder_at=se.str("encoder_at", base["encoder_at"], choices=ENCODER_SIDES),
                      velocity=se.str("velocity", base["velocity"], choices=VELOCITY_SOURCES),
                      latency=se.int("latency", 0, min=0, max=1000),
                      scale=se.float("scale", 1.0, min=0.0, max=1e3),
                      preset=f"{preset}+custom" if custom else preset)
    noise.done()
    bias.done()
    se.done()
    if sensors.encoder_counts == 0 and (se.has("encoder_at") or sensors.velocity == "difference"):
        why = "encoder_at" if se.has("encoder_at") else "velocity: difference"
        raise se.error("encoder_counts", f"must be > 0 where quantization is requested ({why}), got 0")
    return sensors


def _existing(s: Section, key: str, root: str | None) -> str:
    p = resolve_path(s.str(key), root)
    import os
    if not os.path.isfile(p):
        raise s.error(key, f"file not found: {p}")
    return p
