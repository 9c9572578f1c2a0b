"""umm_common.timing and umm_common.stamps against their documented rules."""
import numpy as np
import pytest

from umm_common.stamps import DuplicateStamp, FutureStamp, StaleStamp, StampPolicy
from umm_common.timing import LatencyStats, MissRate

MS = 1_000_000


def test_latency_percentiles_exact_below_the_bound_and_memory_bounded_past_it():
    rng = np.random.default_rng(0)
    x = rng.exponential(1e-3, 5000)
    s = LatencyStats(window=1000, keep=10_000)
    for v in x:
        s.add(float(v))
    whole = s.percentiles((50.0, 99.0), whole_run=True)
    assert whole["p50"] == pytest.approx(np.percentile(x, 50), rel=0, abs=0)
    assert s.percentiles((50.0,))["p50"] == pytest.approx(np.percentile(x[-1000:], 50), rel=0, abs=0)
    assert s.max == x.max() and s.count == 5000
    big = LatencyStats(keep=1000)
    for k in range(100_000):
        big.add(k * 1e-6)
    assert len(big.all) < 1000 and big.count == 100_000          # bounded
    assert big.percentiles((50.0,), whole_run=True)["p50"] == pytest.approx(0.05, rel=0.02)  # still representative


def test_miss_rate_over_the_last_window():
    m = MissRate(window=100)
    m.add(10, 3)
    m.add(50, 2)
    assert m.fraction == pytest.approx(0.05)
    m.add(120, 0)                       # periods 21..120: the first event left the window
    assert m.fraction == pytest.approx(0.02) and m.total == 5


def test_stamp_policy_table():
    p = StampPolicy()
    assert p.check(5 * MS) == StampPolicy.ACCEPT
    assert p.check(6 * MS) == StampPolicy.ACCEPT
    with pytest.raises(DuplicateStamp):
        p.check(6 * MS)
    with pytest.raises(StaleStamp):
        p.check(2 * MS)
    with pytest.raises(FutureStamp):
        p.check(6 * MS + 10 ** 18)
    assert p.check(7 * MS) == StampPolicy.ACCEPT        # the next valid one after a bad one
    assert p.check(0) == StampPolicy.NEW_RUN            # a simulator restarted
    # a new time base: three consistent stamps far from the last one
    q = StampPolicy()
    q.check(10 ** 18)
    for k, verdict in ((1, None), (2, None), (3, StampPolicy.NEW_RUN)):
        if verdict is None:
            with pytest.raises(StaleStamp):
                q.check(k * MS)
        else:
            assert q.check(k * MS) == verdict
    assert q.counts["resyncs"] == 1 and q.last == 3 * MS


def test_realtime_scheduling_puts_every_thread_on_fifo_and_restores_it():
    """SCHED_FIFO for the process's threads (those started inside inherit it) and back to what
    they had; where the system refuses it, one line says so and nothing changes. Checked with
    the kernel's own view of each thread (os.sched_getscheduler)."""
    import os
    import sys
    import threading

    from umm_common.timing import GIL_SWITCH_INTERVAL, realtime_scheduling

    before = os.sched_getscheduler(0)
    switch = sys.getswitchinterval()
    lines = []
    seen = {}
    with realtime_scheduling(10, report=lines.append) as applied:
        if applied:
            assert os.sched_getscheduler(0) == os.SCHED_FIFO
            assert os.sched_getparam(0).sched_priority == 10
            assert sys.getswitchinterval() == pytest.approx(GIL_SWITCH_INTERVAL)
            t = threading.Thread(target=lambda: seen.update(policy=os.sched_getscheduler(0)))
            t.start()
            t.join()
            assert seen["policy"] == os.SCHED_FIFO
        else:
            assert len(lines) == 1 and "SCHED_FIFO refused" in lines[0]
            assert os.sched_getscheduler(0) == before
    assert os.sched_getscheduler(0) == before
    assert sys.getswitchinterval() == pytest.approx(switch)
    with realtime_scheduling(0, report=lines.append) as applied:   # 0: nothing at all
        assert not applied and os.sched_getscheduler(0) == before


def _children(pid):
    """The pids whose parent is ``pid`` (the kernel's /proc view)."""
    import os
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    if int(f.read().rsplit(")", 1)[1].split()[1]) == pid:
                        out.append(int(d))
            except (OSError, ValueError, IndexError):
                pass
    return out


@pytest.mark.skipif(not __import__("sys").platform.startswith("linux"), reason="idle polling is Linux only")
def test_idle_polling_runs_one_sched_idle_poller_per_cpu_for_the_block_and_none_after():
    """Inside the block: ``count`` pollers, children of this process, on SCHED_IDLE (the kernel's
    view) and spinning (state R); after it: none left. A parent killed without
    cleaning up takes its pollers with it (PR_SET_PDEATHSIG)."""
    import os
    import subprocess
    import sys
    import time

    from umm_common.timing import idle_polling

    def state(pid):
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0]

    me = os.getpid()
    before = set(_children(me))
    with idle_polling(count=2) as n:
        assert n == 2
        t_end = time.monotonic() + 10
        while len(set(_children(me)) - before) < 2 and time.monotonic() < t_end:
            time.sleep(0.05)
        pollers = sorted(set(_children(me)) - before)
        assert len(pollers) == 2
        # each sets SCHED_IDLE first thing, then spins: running or runnable, never asleep (on a
        # loaded machine SCHED_IDLE gets no CPU time at all, so what it has used says nothing)
        t_end = time.monotonic() + 30
        while time.monotonic() < t_end and not all(
                os.sched_getscheduler(p) == os.SCHED_IDLE and state(p) == "R" for p in pollers):
            time.sleep(0.05)
        assert all(os.sched_getscheduler(p) == os.SCHED_IDLE for p in pollers)
        assert all(state(p) == "R" for p in pollers)
    assert not set(_children(me)) - before
    # the pollers alone (dma_latency False): /dev/cpu_dma_latency is not opened
    with idle_polling(count=1, dma_latency=False) as n:
        assert n == 1
        fds = []
        for fd in os.listdir("/proc/self/fd"):
            try:
                fds.append(os.readlink(f"/proc/self/fd/{fd}"))
            except OSError:         # (the listing's own descriptor, closed by now)
                pass
        assert "/dev/cpu_dma_latency" not in fds
    # a parent that dies without leaving the block: its pollers end with it
    parent = subprocess.Popen([sys.executable, "-c",
                               "import os, sys, time\n"
                               f"sys.path[:0] = {sys.path!r}\n"
                               "from umm_common.timing import idle_polling\n"
                               "with idle_polling(count=1):\n"
                               "    print('in', flush=True); time.sleep(60)\n"],
                              stdout=subprocess.PIPE)
    assert parent.stdout.readline().strip() == b"in"
    orphans = _children(parent.pid)
    assert len(orphans) == 1
    parent.kill()
    parent.wait()
    def ended(pid):            # gone, or a zombie where nothing reaps orphans
        try:
            return state(pid) == "Z"
        except OSError:
            return True
    t_end = time.monotonic() + 10
    while not ended(orphans[0]) and time.monotonic() < t_end:
        time.sleep(0.05)
    assert ended(orphans[0])


def test_input_wait_answers_each_state_once_and_stops_waiting_for_a_dead_input():
    """InputWait (no ROS): a state waits for its own P and D; the inputs complete it (the
    timer disarmed); a wait that ends without D answers from the freshest and D is not waited
    for until one comes in time; a newer state answers a waiting one first; each state is
    answered exactly once."""
    from umm_common.timing import InputWait
    answers, timer = [], {"armed": 0, "cancelled": 0}
    w = InputWait(("P", "D"), 0.5, lambda s, p: answers.append((s, p, dict(w.latest))),
                  lambda: timer.__setitem__("armed", timer["armed"] + 1),
                  lambda: timer.__setitem__("cancelled", timer["cancelled"] + 1))
    w.state(1, "a")                       # nothing yet: waits
    assert answers == [] and timer["armed"] == 1
    w.input("P", 1, 10.0)
    assert answers == []
    w.input("D", 1, 20.0)                 # complete: answered with its own inputs
    assert [a[:2] for a in answers] == [(1, "a")] and answers[0][2] == {"P": (1, 10.0), "D": (1, 20.0)}
    assert timer["cancelled"] >= 1 and w.pending is None
    w.input("P", 2, 11.0)
    w.state(2, "b")                       # D of 2 missing: waits, then the wait ends
    w.over()
    assert answers[-1][:2] == (2, "b") and answers[-1][2]["D"] == (1, 20.0)
    assert w.late == {"D"} and w.waited_out == 1
    w.input("P", 3, 12.0)
    w.state(3, "c")                       # D not waited for: answered at once
    assert answers[-1][:2] == (3, "c") and w.waited_out == 1
    w.input("D", 1, 0.0)                  # an old D: still late
    assert w.late == {"D"}
    w.input("D", 4, 21.0)                 # ahead of its state: waited for again
    assert w.late == set()
    w.state(5, "e")                       # waits (no P, D of 5) ...
    w.state(6, "f")                       # ... a newer state answers it first; P and D missed
    assert [a[:2] for a in answers][-2:] == [(5, "e"), (6, "f")] and w.late == {"P", "D"}
    w.input("P", 7, 13.0)
    w.input("D", 7, 22.0)                 # both in time again
    w.state(8, "h")
    assert w.pending[0] == 8 and w.take_pending() == (8, "h") and w.pending is None
    assert [a[0] for a in answers] == [1, 2, 3, 5, 6]
    now = InputWait(("P",), 0.0, lambda s, p: answers.append((s, p)))
    now.state(7, "g")                     # wait 0: at once, no timer needed
    assert answers[-1] == (7, "g")


def test_warm_caller_lookup_leaves_no_module_for_the_loggers_first_call():
    """What rclpy's logger does on its first call in a process (inspect.getmodule looking up the
    file of every imported module: ~150 ms with a controller's modules) is done by
    warm_caller_lookup: afterwards inspect knows the file of every module imported so far, so
    a log line in the loop only looks at modules imported since (run in a fresh interpreter:
    this one has logged already)."""
    import subprocess
    import sys
    import textwrap
    code = textwrap.dedent("""
        import inspect, sys
        import numpy, yaml, json, email.mime.text      # some modules with files
        from umm_common.timing import warm_caller_lookup
        with_file = {n for n, m in list(sys.modules.items())
                     if isinstance(getattr(m, "__file__", None), str)}
        before = with_file - set(inspect._filesbymodname)
        warm_caller_lookup()
        after = with_file - set(inspect._filesbymodname)
        print(len(before), len(after))
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    before, after = int(out[0]), int(out[1])
    assert before > 50 and after == 0, (before, after)


def test_steal_share_of_two_readings():
    """cpu_steal reads /proc/stat's steal and total ticks (Linux: steal within total, and never
    decreasing); steal_share is the steal's part of the ticks between two readings, in %."""
    import math
    import sys

    from umm_common.timing import cpu_steal, steal_share

    assert steal_share((10, 1000), (15, 1100)) == 5.0
    assert math.isnan(steal_share(None, (1, 2))) and math.isnan(steal_share((5, 100), (5, 100)))
    if sys.platform.startswith("linux"):
        a = cpu_steal()
        b = cpu_steal()
        assert a is not None and 0 <= a[0] <= a[1] and b[0] >= a[0]     # (iowait may go back: no order on totals)
