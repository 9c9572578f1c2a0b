"""The stamp policy of every umm node, written once (docs/topics.md, "Stamps"). No rclpy.

Each input stream (one topic of one node) keeps a :class:`StampPolicy`. For a message with
stamp s, against the last accepted stamp l:

- first message, or l < s <= l + max_gap: accepted;
- s == 0 after l > 0: a new run (the simulator restarted; lockstep runs start at 0): accepted,
  the node resets its run state;
- s == l: duplicate, dropped (:class:`DuplicateStamp`);
- s < l: stale (late or out of order), dropped (:class:`StaleStamp`);
- s > l + max_gap: a jump into the future, dropped (:class:`FutureStamp`): one bad stamp must
  not make every later valid message look stale;
- ``resync`` dropped stamps in a row that are consistent among themselves (each newer than the
  one before, by at most max_gap) are a new time base (a drive stack restarted, a clock
  stepped): the last of them is accepted as a new run. So a node recovers on the first valid
  message after a bad one, and within ``resync`` messages when the time base really changed.

Every drop is a :class:`BadStamp` (a ``BadMessage``), which the nodes count and report with
their other dropped messages; the policy also counts each kind (``counters()``).
"""
from __future__ import annotations

from .messages import BadMessage

#: a forward jump larger than this (s) is a future stamp, not the next state
MAX_GAP = 1.0
#: consistent dropped stamps in a row that make a new time base
RESYNC = 3


class BadStamp(BadMessage):
    kind = "bad"


class DuplicateStamp(BadStamp):
    kind = "duplicate"


class StaleStamp(BadStamp):
    kind = "stale"


class FutureStamp(BadStamp):
    kind = "future"


class StampPolicy:
    ACCEPT = "accept"
    NEW_RUN = "new_run"

    def __init__(self, max_gap: float = MAX_GAP, resync: int = RESYNC):
        self.max_gap_ns = int(max_gap * 1e9)
        self.resync = int(resync)
        self.last = None
        self._candidate = None
        self._run = 0
        self.counts = {"duplicate": 0, "stale": 0, "future": 0, "new_runs": 0, "resyncs": 0}

    def reset(self) -> None:
        self.last = None
        self._candidate, self._run = None, 0

    def check(self, stamp: int) -> str:
        """ACCEPT or NEW_RUN for a usable stamp (and it becomes the last one); raises a
        BadStamp for one to drop."""
        last = self.last
        if last is None:
            return self._accept(stamp, self.ACCEPT)
        if stamp == 0 and last > 0:
            self.counts["new_runs"] += 1
            return self._accept(stamp, self.NEW_RUN)
        if last < stamp <= last + self.max_gap_ns:
            return self._accept(stamp, self.ACCEPT)
        if self._consistent(stamp):
            self.counts["resyncs"] += 1
            self.counts["new_runs"] += 1
            return self._accept(stamp, self.NEW_RUN)
        if stamp == last:
            self.counts["duplicate"] += 1
            raise DuplicateStamp(f"stamp {stamp * 1e-9:.6f} s repeats the last one")
        if stamp < last:
            self.counts["stale"] += 1
            raise StaleStamp(f"stamp {stamp * 1e-9:.6f} s is older than the last one ({last * 1e-9:.6f} s)")
        self.counts["future"] += 1
        raise FutureStamp(f"stamp {stamp * 1e-9:.6f} s jumps more than {self.max_gap_ns * 1e-9:g} s past "
                          f"the last one ({last * 1e-9:.6f} s)")

    def _consistent(self, stamp: int) -> bool:
        c = self._candidate
        if c is not None and c < stamp <= c + self.max_gap_ns:
            self._run += 1
        else:
            self._run = 1
        self._candidate = stamp
        return self._run >= self.resync

    def _accept(self, stamp: int, verdict: str) -> str:
        self.last = stamp
        self._candidate, self._run = None, 0
        return verdict

    def counters(self) -> dict:
        return {f"stamps_{k}": v for k, v in self.counts.items()}
