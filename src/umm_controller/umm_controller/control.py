"""One control step of the TACD with the adaptive compensator (paper Fig. 2). No rclpy here.

Modes (the paper's three curves plus one):
  pid              u = PID(q* - q)                                  (black curve)
  acd              u = eq. 23 with the computed P, D^ = 0, + PID    (green)
  acd_observer     u = eq. 23 with P and the observers' D^, + PID   (red)
  acd_observer_ff  u = eq. 23 (or 22) with P and D^ + PID + u^_ff, u^_ff = eq. 20 evaluated on the
                   reference (alpha* = ip q*: L J alpha*''' + J R alpha*'' + kw km alpha*') / (kg km)
The total command is clamped to +-u_max of the drives; the PID's anti-windup sees the total.

Command interfaces (docs/controller.md): ``voltage`` publishes u (V, the paper's); ``current``
and ``effort`` (an amplifier in current mode) publish the current the voltage-commanded drive
would carry under u with L neglected, I* = (kg u - kw alpha') / R (A), or ip km I* (N m):
:meth:`umm_dynamics.drive.Drives.command_from_voltage`, the one conversion.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from umm_common.modes import MODES
from umm_dynamics.drive import COMMAND_INTERFACES

from .compensator import AdaptiveCompensator
from .pid import PID

@dataclass(frozen=True)
class ControllerParams:
    mode: str = "acd_observer"
    kp: float = 10.0            # V/rad, paper
    ki: float = 0.01            # V/(rad s), paper
    kd: float = 0.4             # V s/rad, paper
    full_compensator: bool = False   # eq. 22 instead of eq. 23, in every compensated mode
    derivative_tau: float = 0.002    # s, filtered derivatives of eq. 22
    estimate_derivative: bool = False  # eq. 22: include L D^' (off: L P'/ip only)
    i_clamp: float = 1.0             # V, |integral term| limit
    command_interface: str = "voltage"   # what step() returns: V, A or N m (COMMAND_INTERFACES)

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        if self.command_interface not in COMMAND_INTERFACES:
            raise ValueError(f"command_interface must be one of {COMMAND_INTERFACES}, got {self.command_interface!r}")


class TACDController:
    """PID (TACD) + adaptive compensator for the nominal ``drives``; ``step`` -> the command in
    the units of ``params.command_interface`` (u in V by default)."""

    def __init__(self, drives, params: ControllerParams = ControllerParams()):
        self.drives = drives
        self.params = params
        if params.command_interface != "voltage":
            drives.check_interface(params.command_interface, "TACDController", "command_interface")
        self.pid = PID(drives.n, params.kp, params.ki, params.kd, u_max=drives.u_max,
                       i_max=np.minimum(params.i_clamp, drives.u_max))
        full = params.full_compensator
        self.compensator = AdaptiveCompensator(drives, full=full, derivative_tau=params.derivative_tau,
                                               estimate_derivative=params.estimate_derivative)
        self.last_mode = params.mode

    def set_gains(self, params: ControllerParams) -> None:
        """New PID gains and integral clamp (``ros2 param set``); the integral is kept."""
        self.params = params
        n = self.drives.n
        self.pid.kp, self.pid.ki, self.pid.kd = (np.full(n, float(g)) for g in (params.kp, params.ki, params.kd))
        self.pid.i_max = np.minimum(params.i_clamp, self.drives.u_max) * np.ones(n)
        self.pid.i_min = -self.pid.i_max

    def step(self, dt, q, qd, alpha_dot, q_ref, qd_ref, qdd_ref=None, qddd_ref=None, P=None, D_hat=None,
             mode=None) -> np.ndarray:
        """Command for one state. ``mode`` (default: the configured one) may be a degraded
        mode from :func:`degraded_mode`; inputs it does not need may be None."""
        d = self.drives
        mode = self.params.mode if mode is None else mode
        self.last_mode = mode
        n = d.n
        ff = np.zeros(n)
        if mode.startswith("acd"):
            Dh = np.zeros(n) if (D_hat is None or "observer" not in mode) else D_hat
            ff = ff + self.compensator.voltage(alpha_dot, P, Dh, dt)
        if mode.endswith("_ff"):
            a1 = d.ip * np.asarray(qd_ref, float)
            a2 = d.ip * (np.zeros(n) if qdd_ref is None else np.asarray(qdd_ref, float))
            a3 = d.ip * (np.zeros(n) if qddd_ref is None else np.asarray(qddd_ref, float))
            ff = ff + d.nominal_voltage(a1, a2, a3)
        e = np.asarray(q_ref, float) - np.asarray(q, float)
        ed = np.asarray(qd_ref, float) - np.asarray(qd, float)
        u = self.pid.compute(e, dt, ed, feedforward=ff)
        interface = self.params.command_interface
        return u if interface == "voltage" else d.command_from_voltage(interface, u, alpha_dot)
