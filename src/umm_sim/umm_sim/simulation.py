"""One scenario run, control step by control step: the plant, its faults and its sensors.
No rclpy here; :mod:`umm_sim.sim_node` is the ROS shell around it.

- The plant arm is ``arm.scaled(**scenario.hydro_scale)``, plus the scenario's payload
  (``with_payload``) and water current (``with_options(current=...)``): what no other node knows.
- The plant drives start at the nominal file (``load_drives(scenario.drives)``, what the
  observers and compensators keep) and events set parameters to nominal * scale from the
  first control step boundary at or after the event time on (paper: t = 2 s, kv and Mfr x1.2).
- Sensors (:mod:`umm_sim.sensors`): seeded noise, bias, encoder quantization, velocity by
  differencing, latency, on the published measurements only, never on the plant state.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from umm_dynamics import load_arm, load_drives
from umm_common.config import ConfigError
from umm_dynamics.drive import Drives

from .plant import COULOMB_WIDTH, INTERNAL_STEP, Plant
from .sensors import SensorModel

GROUND_TRUTH_GROUPS = ("viscous", "coulomb", "arm_load", "kv", "Mfr", "u_applied", "saturated")


def plant_arm(scenario, arm=None):
    """The scenario's true arm: hydrodynamic multipliers, payload and water current applied to
    the nominal arm (``arm``, loaded from the scenario's files if not given)."""
    if arm is None:
        arm = load_arm(scenario.arm_urdf, scenario.arm_hydro)
    a = arm.scaled(**scenario.hydro_scale)
    if scenario.payload is not None:
        p = scenario.payload
        a = a.with_payload(p.mass, p.center, p.volume)
    return a.with_options(current=scenario.current)


def drives_in_force(nominal: Drives, events, t: float) -> Drives:
    """The plant drives at time t: nominal, then each event with time <= t sets its joints'
    parameters to nominal * scale (relative to nominal; a later event overrides)."""
    arrays = {}
    names = list(nominal.joint_names)
    for ev in events:
        if ev.time > t:
            continue
        mask = np.ones(nominal.n, dtype=bool) if ev.joints is None else np.isin(names, ev.joints)
        for key, factor in ev.scale.items():
            arr = arrays.setdefault(key, getattr(nominal, key).copy())
            arr[mask] = getattr(nominal, key)[mask] * factor
    return replace(nominal, **arrays) if arrays else nominal


class Simulation:
    """The scenario's plant advanced one control period per :meth:`step`; state k is at
    t_k = k * control_period, k = 0 .. steps."""

    def __init__(self, scenario, *, internal_step: float = INTERNAL_STEP,
                 coulomb_width: float = COULOMB_WIDTH, energy: bool = False, arm=None, drives_file=None,
                 command_interface: str = "voltage", source: str | None = None, integration_step=None):
        self.scenario = scenario
        nominal_arm = arm if arm is not None else load_arm(scenario.arm_urdf, scenario.arm_hydro)
        self.arm = plant_arm(scenario, nominal_arm)
        self.joint_names = list(self.arm.joint_names)
        self.n = self.arm.n
        self.nominal = load_drives(drives_file or scenario.drives, self.joint_names)
        self.dt = scenario.control_period
        self.dt_ns = int(round(self.dt * 1e9))
        self.steps = scenario.steps
        ratio = self.dt / internal_step
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            raise ConfigError(scenario.file, "control_period",
                              f"{self.dt} s is not a whole number of internal steps ({internal_step} s)")
        self._ratio = int(round(ratio))
        if scenario.initial_q is not None and len(scenario.initial_q) != self.n:
            raise ConfigError(scenario.file, "plant.initial_q",
                              f"must have {self.n} elements (joints {self.joint_names}), got {len(scenario.initial_q)}")
        for k, ev in enumerate(scenario.events):
            unknown = [j for j in (ev.joints or ()) if j not in self.joint_names]
            if unknown:
                raise ConfigError(scenario.file, f"events[{k}].joints",
                                  f"no joint {unknown[0]!r} in the arm (joints {self.joint_names})")
        # the amplifiers' input (docs/controller.md "Command interfaces"); current and effort
        # need the drives file's current loop: a ConfigError naming ``source`` otherwise
        self.nominal.check_interface(command_interface, source or (drives_file or scenario.drives))
        self.command_interface = command_interface
        self.plant = Plant(self.arm, self.nominal, internal_step=internal_step, coulomb_width=coulomb_width,
                           energy=energy, command_interface=command_interface, integration_step=integration_step)
        self._kwargs = dict(internal_step=internal_step, coulomb_width=coulomb_width, energy=energy, arm=nominal_arm,
                            drives_file=drives_file, command_interface=command_interface, source=source,
                            integration_step=integration_step)
        self.sensors = SensorModel(scenario.sensors, self.n, self.nominal.ip, self.dt)
        # event i takes effect at the first step boundary at or after its time
        self._event_steps = [int(math.ceil(ev.time / self.dt - 1e-9)) for ev in scenario.events]
        self.k = 0
        self.substep = 0                 # internal steps into period k (real time stops inside one)
        self._v_period = np.zeros(self.n, dtype=bool)
        self._i_period = np.zeros(self.n, dtype=bool)
        self.u_applied = np.zeros(self.n)
        self.saturated = np.zeros(self.n, dtype=bool)
        self.voltage_saturations = np.zeros(self.n, dtype=int)
        self.current_saturations = np.zeros(self.n, dtype=int)
        self.max_abs_u = 0.0

    # ------------------------------------------------------------------ run
    def start(self, q0) -> None:
        """State 0: at rest at q0 with the holding current (plant.set_rest)."""
        q0 = np.asarray(q0, dtype=float)
        if q0.shape != (self.n,) or not np.all(np.isfinite(q0)):
            raise ValueError(f"initial q must be {self.n} finite values, got {q0}")
        self.k = 0
        self.substep = 0
        self.sensors.reset()
        self._apply_events()
        self.plant.set_rest(q0)

    def rehearse(self, q0=None) -> None:
        """Run the per-period path (steps with a split command, measurement, ground truth) a few
        times on a throwaway copy of this simulation, so that a real-time run's first periods do
        not pay for loading the compiled kernels and first calls (tens of ms, measured). This
        simulation is not touched."""
        copy = Simulation(self.scenario, **self._kwargs)
        copy.start(np.zeros(self.n) if q0 is None else q0)
        z = np.zeros(self.n)
        half = max(1, self._ratio // 2)
        for _ in range(3):
            copy.step_held([(half, z), (self._ratio - half, z)] if self._ratio > 1 else [(1, z)])
            copy.measurement()
            copy.ground_truth()

    @property
    def finished(self) -> bool:
        return self.k >= self.steps

    @property
    def stamp_ns(self) -> int:
        return self.k * self.dt_ns

    @property
    def steps_per_period(self) -> int:
        return self._ratio

    def step(self, u) -> None:
        """Advance state k -> k+1 with command u held (V at the amplifier input)."""
        self.step_held([(self._ratio, u)])

    def step_held(self, schedule, periods: int = 1) -> None:
        """Advance ``periods`` control periods (state k -> k + periods) with a piecewise
        constant command: ``schedule`` = [(internal steps, u), ...] covering exactly
        periods * steps_per_period internal steps (real time: each command held from the
        internal step at which it arrived). Events take effect at period boundaries."""
        if self.finished:
            raise RuntimeError(f"the run has ended (state {self.k} of {self.steps})")
        if sum(n for n, _ in schedule) != periods * self._ratio:
            raise ValueError(f"schedule covers {sum(n for n, _ in schedule)} internal steps, "
                             f"expected {periods * self._ratio}")
        for nsteps, u in schedule:
            self.advance_steps(nsteps, u)

    def advance_steps(self, nsteps: int, u) -> None:
        """Advance ``nsteps`` internal steps with u held, from wherever inside its control
        period the plant stands (real time: up to a command's arrival, then on); at each period
        boundary k += 1, the period's saturations are booked and events take effect. Stops at
        the run's end."""
        while nsteps > 0 and not self.finished:
            m = min(nsteps, self._ratio - self.substep)
            try:
                u_last, v_sat, i_sat, peak, finite = self.plant.advance_steps(u, m)
            except ValueError:      # hydrodynamics.solve_spd met a non-finite mass matrix
                finite = False
            if not finite:
                raise FloatingPointError(
                    f"the plant state became non-finite in the step from t = {self.k * self.dt:.4f} s "
                    f"(command {np.asarray(u).tolist()}); internal_step or coulomb_width too large?")
            self._v_period |= v_sat
            self._i_period |= i_sat
            if peak > self.max_abs_u:
                self.max_abs_u = peak
            self.u_applied = u_last
            nsteps -= m
            self.substep += m
            if self.substep == self._ratio:
                self.substep = 0
                self.saturated = self._v_period | self._i_period
                self.voltage_saturations += self._v_period
                self.current_saturations += self._i_period
                self._v_period = np.zeros(self.n, dtype=bool)
                self._i_period = np.zeros(self.n, dtype=bool)
                self.k += 1
                self._apply_events()

    def snapshot(self) -> tuple:
        """What :meth:`advance_steps` changes, to :meth:`restore` it (real time: a command
        integrated ahead to the next deadline, taken back when another command arrives)."""
        return (self.plant.y.copy(), self.k, self.substep, self.plant.drives, self.u_applied, self.saturated,
                self._v_period.copy(), self._i_period.copy(), self.voltage_saturations.copy(),
                self.current_saturations.copy(), self.max_abs_u)

    def restore(self, snap: tuple) -> None:
        (y, self.k, self.substep, drives, self.u_applied, self.saturated, self._v_period, self._i_period,
         self.voltage_saturations, self.current_saturations, self.max_abs_u) = snap
        self.plant.y[:] = y
        if drives is not self.plant.drives:
            self.plant.set_drives(drives)

    def _apply_events(self) -> None:
        if self.k in self._event_steps or self.k == 0:
            active = [ev for ev, ke in zip(self.scenario.events, self._event_steps) if ke <= self.k]
            self.plant.set_drives(drives_in_force(self.nominal, active, math.inf))

    # ------------------------------------------------------------------ outputs
    def measurement(self) -> dict:
        """What the drive stack publishes for the present state (sensor model applied):
        joint q, q', effort ip km I (output shaft) and rotor alpha, alpha', km I."""
        d = self.plant.drives
        q, a_dot, cur = self.sensors.measure(self.plant.q, d.ip * self.plant.qd, self.plant.current, self.k)
        return {"q": q, "qd": a_dot / d.ip, "joint_effort": d.joint_effort(cur),
                "alpha": d.ip * q, "alpha_dot": a_dot, "rotor_effort": d.km * cur}

    def ground_truth_labels(self) -> list:
        return ["t", "tool_x", "tool_y", "tool_z"] + [f"{g}.{j}" for g in GROUND_TRUTH_GROUPS for j in self.joint_names]

    def ground_truth(self) -> np.ndarray:
        """The /sim/ground_truth vector of the present state (layout: docs/topics.md):
        u_applied and saturated refer to the step that led to this state (0 at state 0)."""
        d = self.plant.drives
        n = self.n
        out = np.empty(4 + n * len(GROUND_TRUTH_GROUPS))
        out[0] = self.k * self.dt
        self.plant.truth_into(out[1:4 + 3 * n])     # tool position, viscous, coulomb, arm_load
        for g, values in enumerate((d.kv, d.Mfr, self.u_applied, self.saturated), start=3):
            out[4 + g * n:4 + (g + 1) * n] = values
        return out

    def summary(self) -> dict:
        return {"steps": self.k, "voltage_saturations": self.voltage_saturations.tolist(),
                "current_saturations": self.current_saturations.tolist(), "max_abs_u": self.max_abs_u}
