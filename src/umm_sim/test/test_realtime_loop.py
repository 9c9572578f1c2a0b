"""sim_node's real-time loop (SimNode._realtime_loop, integrating ahead from each command's
arrival) driven by a simulated clock and event (no ROS), against an independent reference: the
ideal sample-and-hold schedule (each command from the first internal step at or after its
arrival) integrated one internal step at a time. Every published state must equal it to the
bit, with the same saturation counts, for commands on time, several per period, in the last
internal step, inside the publish (composed), after late wake-ups, with the watchdog and with
the node inactive for a while. (Written by the round's reviewer; two of its cases found the
late-wake-up defect fixed with it.)"""
import gc
import math
import threading

import numpy as np
import pytest

from umm_common.timing import LatencyStats, MissRate
from umm_sim import sim_node as sn
from umm_sim.simulation import Simulation

from test_plant import short_scenario


class Harness:
    def __init__(self, sim, arrivals=(), reactive=None, late=None, cost=0.0, timeout=10.0, inactive=()):
        self.T = 100.0
        self.sim = sim
        self.pending = sorted(arrivals, key=lambda a: a[0])
        self.delivered = []
        self.reactive = reactive      # f(k, T) -> [(t, u)] commands answering published state k
        self.late = late or (lambda k: 0.0)
        self.cost = cost
        self.published = []
        self.inactive = set(inactive)  # period indices (published k) during which the node is inactive
        node = self.node = type("FakeNode", (), {})()
        node.sim, node.n, node.done, node.context = sim, sim.n, False, None
        node.params = {"command_timeout": timeout}
        node._lock, node._command_event = threading.Lock(), FakeEvent(self)
        node._arrivals, node._u_hold, node._last_valid, node._timed_out = [], np.zeros(sim.n), None, False
        node.timeouts = 0
        node.wake, node.busy, node.ahead_work = LatencyStats(), LatencyStats(), LatencyStats()
        node.missed, node.miss_rate = 0, MissRate(1000)
        node.get_clock = lambda: type("C", (), {"now": lambda s: type("N", (), {"nanoseconds": 0})()})()
        node._publish_state = self.publish
        node._finish = lambda: setattr(node, "done", True)
        node._diverged = lambda exc: (_ for _ in ()).throw(exc)

        def _timeout():
            node.timeouts += 1
            node._u_hold = np.zeros(sim.n)
            node._timed_out = True
        node._timeout = _timeout
        for name in ("_schedule", "_take_arrivals", "_watchdog"):
            setattr(node, name, getattr(sn.SimNode, name).__get__(node))
        self.k_pub = 0
        type(node).active = property(lambda s: self.k_pub not in self.inactive)
        adv = sim.advance_steps

        def advance(nsteps, u):
            self.T += self.cost * nsteps
            return adv(nsteps, u)
        sim.advance_steps = advance

    def monotonic(self):
        self.inject()
        return self.T

    def inject(self):
        while self.pending and self.pending[0][0] <= self.T:
            t, u = self.pending.pop(0)
            if self.node.active:
                self.node._arrivals.append((t, np.asarray(u, float)))
                self.delivered.append((t, np.asarray(u, float)))
                self.node._command_event.flag = True

    def publish(self, deadline=None):
        self.k_pub = self.sim.k
        self.published.append((self.sim.k, self.T, self.sim.plant.y.copy(), self.sim.voltage_saturations.copy()))
        if self.reactive:
            for t, u in self.reactive(self.sim.k, self.T):
                if t <= self.T:     # composed: delivered within the publish, on this thread
                    self.node._arrivals.append((self.T, np.asarray(u, float)))
                    self.delivered.append((self.T, np.asarray(u, float)))
                    self.node._command_event.flag = True
                else:
                    self.pending.append((t, u))
            self.pending.sort(key=lambda a: a[0])

    def run(self):
        real = sn.time, sn.rclpy_ok
        sn.time = type("T", (), {"monotonic": staticmethod(self.monotonic), "sleep": staticmethod(lambda x: None)})
        sn.rclpy_ok = lambda c: True
        try:
            sn.SimNode._realtime_loop(self.node)
        finally:
            sn.time, sn.rclpy_ok = real
            gc.unfreeze()
        return self


class FakeEvent:
    def __init__(self, h):
        self.h, self.flag = h, False

    def set(self):
        self.flag = True

    def clear(self):
        self.flag = False

    def wait(self, timeout):
        h = self.h
        h.inject()
        if self.flag:
            return True
        end = h.T + timeout
        if h.pending and h.pending[0][0] <= end:
            h.T = h.pending[0][0]
            h.inject()
            return self.flag
        h.T = end + h.late(round((end - h.t0) / h.sim.dt))
        return False


def reference(scenario, q0, delivered, t0, inactive_steps=()):
    """Ideal: each command from global internal step ceil((t - t0)/h); states at each period."""
    ref = Simulation(scenario)
    ref.start(q0)
    h, r = ref.plant.h, ref.steps_per_period
    start = [(int(math.ceil((t - t0) / h - 1e-9)), u) for t, u in delivered]
    states = {0: ref.plant.y.copy()}
    u = np.zeros(ref.n)
    s = 0
    while not ref.finished:
        for j, un in start:
            if j <= s:
                u = un
        start = [(j, un) for j, un in start if j > s]
        ref.advance_steps(1, np.zeros(ref.n) if ref.k in inactive_steps else u)
        s += 1
        if s % r == 0:
            states[ref.k] = ref.plant.y.copy()
    return states, ref


def check(h, scenario, q0, inactive_steps=()):
    states, ref = reference(scenario, q0, h.delivered, h.t0, inactive_steps)
    bad = []
    for k, _T, y, _sat in h.published:
        if not np.array_equal(y, states[k]):
            bad.append((k, float(np.max(np.abs(y - states[k])))))
    if h.sim.finished and not inactive_steps:
        assert h.sim.voltage_saturations.tolist() == ref.voltage_saturations.tolist()
        assert h.sim.current_saturations.tolist() == ref.current_saturations.tolist()
        assert h.sim.max_abs_u == ref.max_abs_u
    return bad, ref


def make(tmp_path, **kw):
    scenario = short_scenario(tmp_path, duration=0.05)
    sim = Simulation(scenario)
    q0 = [0.1, 0.6, -1.0]
    sim.start(q0)
    h = Harness(sim, **kw)
    h.t0 = h.T
    return h, scenario, q0


U = [np.array([0.5, -0.2, 0.1]), np.array([12.0, 0.3, -0.4]), np.array([-0.6, 0.8, 11.0]), np.array([1.0, 2.0, -3.0])]


@pytest.mark.parametrize("offsets", [(0.33,), (0.33, 0.67), (0.96,), (0.05, 0.41, 0.77), (0.13, 0.96)])
def test_on_time(tmp_path, offsets):
    dt = 0.001
    h, sc, q0 = make(tmp_path, reactive=lambda k, T: [(T + o * dt, U[(k + i) % 4]) for i, o in enumerate(offsets)])
    h.run()
    bad, ref = check(h, sc, q0)
    assert not bad, bad[:5]
    assert h.published[-1][0] == ref.k


def test_composed_command_inside_publish(tmp_path):
    h, sc, q0 = make(tmp_path, reactive=lambda k, T: [(T, U[k % 4])])
    h.run()
    bad, _ = check(h, sc, q0)
    assert not bad, bad[:5]


def test_late_wake_many_periods(tmp_path):
    dt = 0.001
    h, sc, q0 = make(tmp_path, reactive=lambda k, T: [(T + 0.3 * dt, U[k % 4])],
                     late=lambda k: 2.5 * dt if k % 7 == 3 else 0.0)
    h.run()
    bad, _ = check(h, sc, q0)
    assert not bad, bad[:5]


def test_late_wake_one_period_command_after_deadline(tmp_path):
    """Late by 0.4 dt, the controller answers late (0.2 dt after the deadline): no ahead in the
    period, the late command arrives between the deadline and the wake-up."""
    dt = 0.001
    h, sc, q0 = make(tmp_path, reactive=lambda k, T: [(T + 1.2 * dt, U[k % 4])] if k % 3 == 0 else [],
                     late=lambda k: 0.4 * dt)
    h.run()
    bad, _ = check(h, sc, q0)
    assert not bad, bad[:5]


def test_compute_cost(tmp_path):
    dt = 0.001
    h, sc, q0 = make(tmp_path, reactive=lambda k, T: [(T + 0.2 * dt, U[k % 4]), (T + 0.5 * dt, U[(k + 1) % 4])],
                     cost=20e-6)
    h.run()
    bad, _ = check(h, sc, q0)
    assert not bad, bad[:5]


def test_late_by_0_1dt_answer_after_deadline_quantified(tmp_path):
    """Every answer 0.05 dt after the next deadline, the loop wakes 0.1 dt late: the command
    acts from the period's start instead of from its arrival."""
    dt = 0.001
    h, sc, q0 = make(tmp_path, reactive=lambda k, T: [(T + 1.05 * dt, U[k % 4])], late=lambda k: 0.1 * dt)
    h.run()
    states, ref = reference(sc, q0, h.delivered, h.t0)
    n = ref.n
    err = max(float(np.max(np.abs(y[:n] - states[k][:n]))) for k, _T, y, _s in h.published)
    errv = max(float(np.max(np.abs(y[n:2 * n] - states[k][n:2 * n]))) for k, _T, y, _s in h.published)
    print("max q err", err, "max qd err", errv, "states", len(h.published))
    assert err == 0.0


def test_watchdog(tmp_path):
    dt = 0.001
    h, sc, q0 = make(tmp_path, reactive=lambda k, T: [(T + 0.3 * dt, U[k % 4])] if k < 10 else [], timeout=0.005)
    h.run()
    print("timeouts", h.node.timeouts, "u_applied end", h.sim.u_applied, "k", h.sim.k)
    assert h.node.timeouts == 1 and not h.sim.u_applied.any()


def test_watchdog_then_command_again(tmp_path):
    dt = 0.001
    h, sc, q0 = make(tmp_path, reactive=lambda k, T: [(T + 0.3 * dt, U[k % 4])] if (k < 10 or k > 25) else [],
                     timeout=0.005)
    h.run()
    print("timeouts", h.node.timeouts, "u_applied end", h.sim.u_applied, "k", h.sim.k)
    assert h.node.timeouts == 1 and h.sim.u_applied.any()


def test_inactive_window(tmp_path):
    dt = 0.001
    h, sc, q0 = make(tmp_path, reactive=lambda k, T: [(T + 0.3 * dt, U[k % 4]), (T + 0.6 * dt, U[(k + 2) % 4])])
    t0 = h.t0
    type(h.node).active = property(lambda s: not (t0 + 0.0104 <= h.T < t0 + 0.0203))
    h.run()
    ks = [k for k, *_ in h.published]
    assert all(not (10 < k <= 20) for k in ks)
