"""The DC drive of one joint (NOTES.md section 1, paper eq. 1): the one drive model of umm.

Used by the simulator (with the plant's "true" parameters), by the observers and by the
compensators (with the nominal ones). Every quantity is an array over the joints, so one
:class:`Drives` holds all n drives of an arm::

    q'        = alpha' / ip
    J alpha'' = km I - kv alpha' - Mc(alpha') - P/ip - D
    L I'      = kg u - kw alpha' - R I
    Mc(a)     = Mfr sign(a)

u is the command at the amplifier input (V), kg u the armature voltage. Rotor side means a
torque divided by ip.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numba import njit

from umm_common.config import ConfigError, Section, load_yaml, sequence_of_names

#: Parameter names, their meaning and unit (the drive YAML uses these keys).
PARAMETERS = {
    "J": "rotor plus gearbox inertia reduced to the rotor, kg m^2",
    "R": "armature resistance, Ohm",
    "L": "armature inductance, H",
    "kg": "amplifier gain, V/V",
    "ip": "gear ratio (rotor angle / output angle)",
    "kw": "back-EMF constant, V s/rad",
    "km": "torque constant, N m/A",
    "kv": "viscous friction, N m s/rad (rotor side)",
    "Mfr": "Coulomb friction torque, N m (rotor side)",
    "u_max": "command limit at the amplifier input, V (|u| <= u_max)",
    "i_max": "armature current limit, A (|I| <= i_max)",
}
_POSITIVE = ("J", "R", "L", "kg", "ip", "kw", "km", "u_max", "i_max")


# -- eq. 1, one drive, compiled: the single definition shared by :class:`Drives` (NumPy,
# broadcasting through the flat kernels below) and by compiled integrators (umm_sim's plant) ------
@njit(cache=True)
def coulomb_torque(Mfr, alpha_dot, width):
    """Mc(alpha') of eq. 1 for one drive: Mfr sign(alpha') (0 at 0), or with ``width`` > 0
    the smoothed Mfr tanh(alpha'/width) (width in rad/s, rotor side)."""
    if width > 0.0:
        return Mfr * math.tanh(alpha_dot / width)
    if alpha_dot > 0.0:
        return Mfr
    if alpha_dot < 0.0:
        return -Mfr
    return 0.0


@njit(cache=True)
def rotor_drive_torque(km, current, kv, alpha_dot, coulomb):
    """km I - kv alpha' - Mc(alpha') of eq. 1: the torque the motor delivers to the load
    (rotor side), so that J alpha'' = rotor_drive_torque - P/ip - D."""
    return km * current - kv * alpha_dot - coulomb


@njit(cache=True)
def armature_current_rate(armature_voltage, kw, alpha_dot, R, current, L):
    """I' of eq. 1 for one drive: (V - kw alpha' - R I) / L with V = kg u the armature voltage."""
    return (armature_voltage - kw * alpha_dot - R * current) / L


@njit(cache=True)
def _coulomb_flat(Mfr, alpha_dot, width, out):
    for i in range(out.shape[0]):
        out[i] = coulomb_torque(Mfr[i], alpha_dot[i], width)


def _flatten(*arrays):
    """Broadcast the arguments (NumPy rules) and flatten them for the flat kernels above."""
    b = np.broadcast_arrays(*[np.asarray(a, dtype=float) for a in arrays])
    return [np.ascontiguousarray(x).ravel() for x in b], b[0].shape


def _coulomb_broadcast(Mfr, alpha_dot, width):
    if (type(alpha_dot) is np.ndarray and alpha_dot.dtype == np.float64 and alpha_dot.shape == Mfr.shape
            and alpha_dot.ndim == 1):       # the per-step case: one value per drive, no broadcasting
        out = np.empty(Mfr.shape[0])
        _coulomb_flat(Mfr, np.ascontiguousarray(alpha_dot), float(width), out)
        return out
    (m, a), shape = _flatten(Mfr, alpha_dot)
    out = np.empty(m.shape[0])
    _coulomb_flat(m, a, float(width), out)
    return out.reshape(shape)


_NONNEGATIVE = ("kv", "Mfr")


@dataclass(frozen=True)
class Drives:
    """Parameters of n DC drives, one array entry per joint (order of ``joint_names``)."""

    joint_names: tuple
    J: np.ndarray
    R: np.ndarray
    L: np.ndarray
    kg: np.ndarray
    ip: np.ndarray
    kw: np.ndarray
    km: np.ndarray
    kv: np.ndarray
    Mfr: np.ndarray
    u_max: np.ndarray
    i_max: np.ndarray

    @property
    def n(self) -> int:
        return len(self.joint_names)

    # -- paper eq. 1 -------------------------------------------------------
    def coulomb(self, alpha_dot, width: float = 0.0) -> np.ndarray:
        """Mc(alpha') of eq. 1: Mfr sign(alpha') (0 at 0); with ``width`` > 0 the smoothed
        Mfr tanh(alpha'/width) used by the simulator (width in rad/s, rotor side)."""
        return _coulomb_broadcast(self.Mfr, np.asarray(alpha_dot, dtype=float), float(width))

    def rotor_acceleration(self, motor_torque, alpha_dot, P, D=0.0) -> np.ndarray:
        """alpha'' of eq. 1: (km I - kv alpha' - Mc(alpha') - P/ip - D) / J, from the motor
        torque km I (rotor side), the output-shaft load P and the unmodelled rotor torque D
        (the observers' model with D = 0)."""
        a = np.asarray(alpha_dot, dtype=float)
        drive = rotor_drive_torque(1.0, np.asarray(motor_torque, dtype=float), self.kv, a, self.coulomb(a))
        acc = drive - np.asarray(P, dtype=float) / self.ip
        if not (np.isscalar(D) and D == 0.0):
            acc = acc - D
        return acc / self.J

    def rotor_state(self, qd, effort):
        """(alpha', km I) from what ``joint_states`` carries (q' rad/s, effort = ip km I, the
        output-shaft torque of the measured current): alpha' = ip q', km I = effort / ip.
        The one place the joint-side measurement is turned into the drive's rotor side."""
        return self.ip * np.asarray(qd, dtype=float), np.asarray(effort, dtype=float) / self.ip

    def steady_speed(self, u) -> np.ndarray:
        """Steady rotor speed at constant command u, no load, moving forward:
        (kg km u - R Mfr) / (R kv + kw km)."""
        return (self.kg * self.km * np.asarray(u, dtype=float) - self.R * self.Mfr) / (
            self.R * self.kv + self.kw * self.km)

    def nominal_voltage(self, alpha_dot, alpha_ddot, alpha_dddot=0.0) -> np.ndarray:
        """u^ of eq. 20: the command under which the nominal unloaded drive
        L J alpha''' + J R alpha'' + kw km alpha' = kg km u^ follows the given rotor motion."""
        return (self.L * self.J * alpha_dddot + self.J * self.R * alpha_ddot
                + self.kw * self.km * alpha_dot) / (self.kg * self.km)

    # -- variants ----------------------------------------------------------
    def scaled(self, **factors: float) -> "Drives":
        """A copy with parameters multiplied, e.g. ``drives.scaled(kv=1.2, Mfr=1.2)``."""
        changes = {}
        for key, factor in factors.items():
            if key not in PARAMETERS:
                raise KeyError(f"Drives.scaled: unknown parameter {key!r} (known: {', '.join(PARAMETERS)})")
            changes[key] = getattr(self, key) * float(factor)
        return replace(self, **changes)

def load_drives(path: str, joint_names=None) -> Drives:
    """Read a drive YAML (``defaults`` for every joint, then per-joint overrides)::

        defaults: {J: 1.0e-4, R: 0.2, L: 0.002, kg: 35.0, ip: 100.0, kw: 0.02, km: 0.02,
                   kv: 0.005, Mfr: 0.06, u_max: 10.0, i_max: 200.0}
        joints:
          joint1: {}
          joint2: {Mfr: 0.07}

    If ``joint_names`` is given (normally ``arm.joint_names``), the file must list exactly
    those joints, and the result is in that order.
    """
    data = load_yaml(path)
    top = Section(data, path)
    defaults = top.section("defaults")
    default_values = {}
    for key in PARAMETERS:
        if defaults.has(key):
            default_values[key] = _param(defaults, key)
    defaults.done()
    joints = top.section("joints", required=True)
    names = sequence_of_names(joints.keys(), path, "joints")
    if not names:
        raise ConfigError(path, "joints", "must list at least one joint")
    if joint_names is not None:
        missing = [j for j in joint_names if j not in names]
        extra = [j for j in names if j not in joint_names]
        if missing:
            raise ConfigError(path, f"joints.{missing[0]}", "missing: the arm has this joint")
        if extra:
            raise ConfigError(path, f"joints.{extra[0]}", "the arm has no joint of this name")
        names = list(joint_names)
    values = {key: [] for key in PARAMETERS}
    for name in names:
        js = joints.section(name)
        for key in PARAMETERS:
            if js.has(key):
                values[key].append(_param(js, key))
            elif key in default_values:
                values[key].append(default_values[key])
            else:
                raise ConfigError(path, f"joints.{name}.{key}", f"missing (and no defaults.{key}): {PARAMETERS[key]}")
        js.done()
    top.done()
    return Drives(joint_names=tuple(names), **{k: np.array(v, dtype=float) for k, v in values.items()})


def _param(s: Section, key: str) -> float:
    if key in _POSITIVE:
        return s.float(key, min=0.0, strict=True)
    return s.float(key, min=0.0)
