"""The drive command switch inside the interval (real time: a command acts from its arrival):
the angle filter's current estimate I^ against the simulator's plant (umm_sim.plant.Plant, the
arm and eq. 1's electrical equation integrated by its own RK4 on the 0.1 ms grid), driven in
the real-time loop's sample and hold (docs/sim.md: each command from the first internal step at
or after its arrival, the previous one until then). References are the plant's true current,
never the observer's output."""
import math
import os

import numpy as np
import pytest

from umm_dynamics import load_arm, load_drives
from umm_observer.observer import AngleObserver, AngleObserverParams, DriveCommands

umm_sim_plant = pytest.importorskip("umm_sim.plant")

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..", ".."))
DT = 1e-3
H = 1e-4                 # the plant's internal step
STEPS = int(round(DT / H))


@pytest.fixture(scope="module")
def rig():
    arm = load_arm(os.path.join(ROOT, "config/paper_arm.urdf"), os.path.join(ROOT, "config/paper_arm_hydro.yaml"))
    drives = load_drives(os.path.join(ROOT, "config/paper_drives.yaml"), arm.joint_names)
    return arm, drives


def realtime_run(arm, drives, T=0.4, seed=3):
    """The plant in the real-time loop's style: the command answering state k (a slow sine plus
    a random part per period, V) arrives 0.25-0.65 ms after it and acts from the first internal
    step at or after its arrival; before that the answer to state k-1 is held. Returns per
    state (rotor angle, rotor speed, true current) and per answered state (command, delay s)."""
    rng = np.random.default_rng(seed)
    plant = umm_sim_plant.Plant(arm, drives)
    plant.set_rest(np.array([0.1, 0.6, -1.0]))
    n, ip = arm.n, drives.ip
    held = np.zeros(n)
    states, commands = [], []
    for k in range(int(round(T / DT)) + 1):
        states.append((ip * plant.q, ip * plant.qd, plant.current))
        t = k * DT
        u = 0.05 * np.sin(2 * math.pi * 3 * t + np.arange(n)) + 0.03 * rng.standard_normal(n)
        delay = float(rng.uniform(2.5e-4, 6.5e-4))
        commands.append((u, delay))
        m = math.ceil(delay / H - 1e-9)            # the first internal step at or after the arrival
        plant.advance_steps(held, m)
        plant.advance_steps(u, STEPS - m)
        held = u
    return states, commands


def estimate_currents(drives, states, commands, use_switch, noise=0.4, seed=4):
    """The angle filter through the run with the measured current noisy (std ``noise`` A):
    state k+1 with the answer to state k, held from its arrival (``use_switch``) or over the
    whole interval (switch 0); returns I^ per state."""
    rng = np.random.default_rng(seed)
    obs = AngleObserver(drives, AngleObserverParams())
    km, n = drives.km, drives.n
    out = []
    for k, (alpha, speed, cur) in enumerate(states):
        cmd, before, switch = None, None, 0.0
        if k >= 1:
            cmd, delay = commands[k - 1]
            before = commands[k - 2][0] if k >= 2 else np.zeros(n)
            switch = delay if use_switch else 0.0
        measured = km * (cur + noise * rng.standard_normal(n))
        obs.update(DT if k else 0.0, alpha, speed, measured, np.zeros(n), cmd, before, switch)
        out.append(obs.current_estimate)
    return np.array(out)


def test_switch_at_the_arrival_follows_the_plant_current(rig):
    """With the switch at each command's arrival I^ follows the plant's current to a few
    thousandths of an ampere (the 0.4 A noise filtered by the model); holding the new command
    over the whole interval (switch 0, lockstep's model) is ten times worse and more, because
    kg du / L over 0.25-0.65 ms is tenths of an ampere a period."""
    arm, drives = rig
    states, commands = realtime_run(arm, drives)
    true = np.array([s[2] for s in states])
    m = slice(100, None)          # after the filter's start
    err_switch = estimate_currents(drives, states, commands, True)[m] - true[m]
    err_whole = estimate_currents(drives, states, commands, False)[m] - true[m]
    rms_switch = float(np.sqrt(np.mean(err_switch ** 2)))
    rms_whole = float(np.sqrt(np.mean(err_whole ** 2)))
    assert rms_switch < 0.01, rms_switch
    assert rms_switch < 0.1 * rms_whole, (rms_switch, rms_whole)
    assert rms_whole > 0.1          # the run does exercise the switch


def test_switch_zero_or_none_is_the_whole_interval(rig):
    """switch 0 or no command before: exactly the command over the whole interval (the same
    numbers as without the arguments)."""
    arm, drives = rig
    states, commands = realtime_run(arm, drives, T=0.05)
    results = []
    for mode in ("plain", "zero", "none"):
        obs = AngleObserver(drives)
        rows = []
        for k, (alpha, speed, cur) in enumerate(states):
            cmd = commands[k - 1][0] if k else None
            args = {"plain": (), "zero": (np.ones(3), 0.0), "none": (None, 5e-4)}[mode]
            rows.append(obs.update(DT if k else 0.0, alpha, speed, drives.km * cur, np.zeros(3), cmd, *args))
        results.append(np.array(rows))
    assert np.array_equal(results[0], results[1]) and np.array_equal(results[0], results[2])


def test_drive_commands_arrival_delay_and_the_command_before():
    """held_over: the command answering the previous state, the one held before it (the newest
    answering an earlier state, also when states were skipped or a command was missing) and the
    arrival delay (receipt - answered stamp, s); without a receipt time no delay."""
    c = DriveCommands()
    ms = 1_000_000
    assert c.held_over(None) == (None, None, None)
    c.add(np.full(3, 0.0), 0, 0, received=400_000)
    c.add(np.full(3, 1.0), 1 * ms, 1 * ms, received=1 * ms + 350_000)
    cmd, before, delay = c.held_over(0)
    assert np.all(cmd == 0.0) and before is None and delay == pytest.approx(4e-4)
    cmd, before, delay = c.held_over(1 * ms)
    assert np.all(cmd == 1.0) and np.all(before == 0.0) and delay == pytest.approx(3.5e-4)
    # state 2's command never came; state 3's did: the one held before is still state 1's
    c.add(np.full(3, 3.0), 3 * ms, 3 * ms, received=3 * ms + 600_000)
    cmd, before, delay = c.held_over(2 * ms)
    assert cmd is None and delay is None and np.all(before == 1.0) and c.missing == 1
    cmd, before, delay = c.held_over(3 * ms)
    assert np.all(cmd == 3.0) and np.all(before == 1.0) and delay == pytest.approx(6e-4)
    # a state the observer skipped (5 processed after 3): 4's command is the one held before 5's
    c.add(np.full(3, 4.0), 4 * ms, 4 * ms, received=4 * ms + 300_000)
    c.add(np.full(3, 5.0), 5 * ms, 5 * ms, received=5 * ms + 500_000)
    cmd, before, delay = c.held_over(5 * ms)
    assert np.all(cmd == 5.0) and np.all(before == 4.0) and delay == pytest.approx(5e-4)
    # held_before: the same pairing and counters, the command alone; no receipt time: no delay
    c.add(np.full(3, 6.0), 6 * ms, 6 * ms)
    c.add(np.full(3, 7.0), 7 * ms, 7 * ms)
    assert np.all(c.held_before(6 * ms) == 6.0)
    cmd, before, delay = c.held_over(7 * ms)
    assert np.all(cmd == 7.0) and np.all(before == 6.0) and delay is None
    assert c.used == 6 and c.missing == 1
    c.reset()                       # a new run: nothing held before
    c.add(np.full(3, 8.0), 0, 0, received=100_000)
    assert c.held_over(0)[1] is None
