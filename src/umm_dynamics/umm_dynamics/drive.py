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
#: Optional parameters: the amplifier's current loop, needed only by a drive commanded in
#: current or torque (docs/controller.md, "Command interfaces"); 0 = not given.
OPTIONAL = {
    "current_bandwidth": "closed-loop bandwidth of the amplifier's current loop, rad/s "
                         "(current/effort command interfaces)",
}
#: What a command means at the amplifier input (controller_node and sim_node ``command_interface``):
#: the paper's voltage u (V), an armature current I* (A), or an output-shaft torque ip km I* (N m).
COMMAND_INTERFACES = ("voltage", "current", "effort")
COMMAND_UNITS = {"voltage": "V", "current": "A", "effort": "N m"}
#: What the effort of ``joint_states`` carries, per drive (drives file key ``joint_state_effort``):
#: the output-shaft torque of the measured current, ip km I (N m; umm's simulator, and
#: ros2_control hardware that reports torque), or the measured current I itself (A; many
#: current-mode amplifiers).
EFFORT_MEANINGS = ("torque", "current")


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


#: the amplifier's input: 0 = voltage u (V, the paper's), 1 = current set-point I* (A)
AMP_VOLTAGE, AMP_CURRENT = 0, 1


@njit(cache=True)
def amplifier_voltage(amp, command, kg, u_max, wc, L, R, kw, alpha_dot, current):
    """Armature voltage V of the amplifier. Voltage input: V = kg u (u already clipped to
    u_max). Current input (set-point I*, A): an ideal current loop of bandwidth wc, i.e. a
    proportional loop with back-EMF and resistive feed-forward, V = L wc (I* - I) + kw alpha' + R I,
    so that L I' = L wc (I* - I): I/I* = wc / (s + wc); limited to the armature's +-kg u_max
    (then I' follows eq. 1 with the limited voltage). Returns (V, voltage-limited)."""
    if amp == AMP_VOLTAGE:
        return kg * command, False
    V = L * wc * (command - current) + kw * alpha_dot + R * current
    vmax = kg * u_max
    if V > vmax:
        return vmax, True
    if V < -vmax:
        return -vmax, True
    return V, False


@njit(cache=True)
def _coulomb_flat(Mfr, alpha_dot, width, out):
    for i in range(out.shape[0]):
        out[i] = coulomb_torque(Mfr[i], alpha_dot[i], width)


@njit(cache=True)
def _rotor_acceleration_flat(J, kv, Mfr, ip, motor_torque, alpha_dot, P, out):
    """alpha'' of eq. 1 with D = 0, one value per drive (the per-step case of
    :meth:`Drives.rotor_acceleration`): the same operations, in the same order."""
    for i in range(out.shape[0]):
        mc = coulomb_torque(Mfr[i], alpha_dot[i], 0.0)
        out[i] = (rotor_drive_torque(1.0, motor_torque[i], kv[i], alpha_dot[i], mc) - P[i] / ip[i]) / J[i]


def _per_drive(x, n) -> bool:
    return type(x) is np.ndarray and x.dtype == np.float64 and x.shape == (n,)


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
    current_bandwidth: np.ndarray | None = None   # rad/s per drive (OPTIONAL); None = not given
    joint_state_effort: tuple | None = None       # EFFORT_MEANINGS per drive; None = all "torque"

    @property
    def n(self) -> int:
        return len(self.joint_names)

    # -- command interfaces (docs/controller.md): the one conversion ---------------------
    def check_interface(self, interface: str, source: str, field: str = "command_interface") -> None:
        """ConfigError (naming ``source`` and ``field``) unless these drives can be commanded
        through ``interface``: current and effort need every drive's current-loop bandwidth."""
        if interface not in COMMAND_INTERFACES:
            raise ConfigError(source, field, f"must be one of {', '.join(COMMAND_INTERFACES)}, got {interface!r}")
        if interface != "voltage":
            bw = self.current_bandwidth
            missing = [j for j, b in zip(self.joint_names, bw if bw is not None else [0.0] * self.n) if not b > 0]
            if missing:
                raise ConfigError(source, field, f"{interface} needs the amplifiers' current loop, but the drives "
                                                 f"file gives no current_bandwidth for {', '.join(missing)} "
                                                 f"(docs/arm_format.md)")

    def command_from_voltage(self, interface: str, u, alpha_dot) -> np.ndarray:
        """The command of ``interface`` that makes a current-controlled drive behave as the
        voltage-commanded drive under u, with L neglected (eq. 23's model): the current the
        armature would carry, I* = (kg u - kw alpha') / R (eq. 1 with L I' = 0), limited to
        +-i_max; ``effort`` = ip km I* (output shaft). ``voltage``: u itself."""
        u = np.asarray(u, dtype=float)
        if interface == "voltage":
            return u
        current = np.clip((self.kg * u - self.kw * np.asarray(alpha_dot, dtype=float)) / self.R,
                          -self.i_max, self.i_max)
        return current if interface == "current" else self.ip * self.km * current

    def current_from_command(self, interface: str, command) -> np.ndarray:
        """The current set-point I* (A) of a current or effort command (effort / (ip km))."""
        c = np.asarray(command, dtype=float)
        if interface == "current":
            return c
        if interface == "effort":
            return c / (self.ip * self.km)
        raise ValueError(f"a {interface} command has no current set-point")

    def command_limit(self, interface: str) -> np.ndarray:
        """|command| limit of ``interface``: u_max (V), i_max (A) or ip km i_max (N m)."""
        return {"voltage": self.u_max, "current": self.i_max,
                "effort": self.ip * self.km * self.i_max}[interface]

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
        n = self.n
        if (np.isscalar(D) and D == 0.0 and _per_drive(a, n) and _per_drive(motor_torque, n) and _per_drive(P, n)
                and self.J.shape == (n,)):          # the per-step case: compiled, no temporaries
            out = np.empty(n)
            _rotor_acceleration_flat(self.J, self.kv, self.Mfr, self.ip, np.ascontiguousarray(motor_torque),
                                     np.ascontiguousarray(a), np.ascontiguousarray(P), out)
            return out
        drive = rotor_drive_torque(1.0, np.asarray(motor_torque, dtype=float), self.kv, a, self.coulomb(a))
        acc = drive - np.asarray(P, dtype=float) / self.ip
        if not (np.isscalar(D) and D == 0.0):
            acc = acc - D
        return acc / self.J

    def _effort_per_current(self) -> np.ndarray:
        """effort / I of ``joint_states`` per drive: ip km (torque) or 1 (current)."""
        cached = self.__dict__.get("_epc")
        if cached is None:
            meaning = self.joint_state_effort or ("torque",) * self.n
            cached = np.array([ip * km if m == "torque" else 1.0 for m, ip, km in zip(meaning, self.ip, self.km)])
            object.__setattr__(self, "_epc", cached)
        return cached

    def rotor_state(self, qd, effort):
        """(alpha', km I) from what ``joint_states`` carries (q' rad/s; effort = ip km I, the
        output-shaft torque of the measured current, or I itself, per ``joint_state_effort``):
        alpha' = ip q', km I = km effort / (effort per ampere). The one place the joint-side
        measurement is turned into the drive's rotor side (its inverse: :meth:`joint_effort`)."""
        motor_torque = self.km * np.asarray(effort, dtype=float) / self._effort_per_current()
        return self.ip * np.asarray(qd, dtype=float), motor_torque

    def joint_effort(self, current) -> np.ndarray:
        """The effort ``joint_states`` carries for armature current I: ip km I or I
        (``joint_state_effort``)."""
        return self._effort_per_current() * np.asarray(current, dtype=float)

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

    Optional keys (OPTIONAL, in ``defaults`` or per joint): ``current_bandwidth`` (rad/s), the
    amplifier's current loop, needed by the current and effort command interfaces;
    ``joint_state_effort`` (torque | current, default torque): what the effort of
    ``joint_states`` carries (EFFORT_MEANINGS).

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
    default_optional = {k: defaults.float(k, min=0.0, strict=True) for k in OPTIONAL if defaults.has(k)}
    default_effort = defaults.str("joint_state_effort", "torque", choices=EFFORT_MEANINGS)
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
    optional = {key: [] for key in OPTIONAL}
    effort = []
    for name in names:
        js = joints.section(name)
        for key in PARAMETERS:
            if js.has(key):
                values[key].append(_param(js, key))
            elif key in default_values:
                values[key].append(default_values[key])
            else:
                raise ConfigError(path, f"joints.{name}.{key}", f"missing (and no defaults.{key}): {PARAMETERS[key]}")
        for key in OPTIONAL:
            if js.has(key):
                optional[key].append(js.float(key, min=0.0, strict=True))
            else:
                optional[key].append(default_optional.get(key, 0.0))
        effort.append(js.str("joint_state_effort", default_effort, choices=EFFORT_MEANINGS))
        js.done()
    top.done()
    return Drives(joint_names=tuple(names), **{k: np.array(v, dtype=float) for k, v in values.items()},
                  **{k: (np.array(v, dtype=float) if any(x > 0 for x in v) else None) for k, v in optional.items()},
                  joint_state_effort=tuple(effort))


def _param(s: Section, key: str) -> float:
    if key in _POSITIVE:
        return s.float(key, min=0.0, strict=True)
    return s.float(key, min=0.0)
