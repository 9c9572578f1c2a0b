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


@dataclass(frozen=True)
class Sensors:
    seed: int = 0
    position_noise: float = 0.0      # rad, std of output-shaft angle noise
    velocity_noise: float = 0.0      # rad/s, std of rotor speed noise
    current_noise: float = 0.0       # A, std of current noise
    encoder_counts: int = 0          # counts per output revolution (0 = no quantization)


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
    se = s.section("sensors")
    noise = se.section("noise")
    sensors = Sensors(seed=se.int("seed", 0, min=0),
                      position_noise=noise.float("position", 0.0, min=0.0),
                      velocity_noise=noise.float("velocity", 0.0, min=0.0),
                      current_noise=noise.float("current", 0.0, min=0.0),
                      encoder_counts=se.int("encoder_counts", 0, min=0))
    noise.done()
    se.done()
    s.done()
    return Scenario(file=path, name=name, duration=duration, control_period=dt, arm_urdf=urdf,
                    arm_hydro=hydro, drives=drives, path=path_dict, hydro_scale=hydro_scale,
                    payload=payload, current=current, initial_q=initial_q, events=tuple(events),
                    sensors=sensors)


def _existing(s: Section, key: str, root: str | None) -> str:
    p = resolve_path(s.str(key), root)
    import os
    if not os.path.isfile(p):
        raise s.error(key, f"file not found: {p}")
    return p
