"""The paper's step 1 per state, without middleware: what idp_node computes for every
``joint_states`` message, shared by the node and the offline replay (umm_observer.replay).

P = inverse_dynamics(q, qd, qdd*(t)) (paper eq. 3, evaluation ``measured``) or
inverse_dynamics(q*, qd*, qdd*) (``desired``), output-shaft N m, with the reference sampled at
the state's stamp on the states' clock (``AnchoredReference``: a reference stamped 0 starts at
the first state of the run). Before a reference is set, P is evaluated with qdd = 0.
"""
from __future__ import annotations

import numpy as np

from .trajectory import AnchoredReference, JointReference

EVALUATIONS = ("measured", "desired")


class InverseDynamicsCalculator:
    """P for every state of a run (paper eq. 3) on ``arm`` (umm_dynamics.Arm)."""

    def __init__(self, arm, evaluation: str = "measured"):
        if evaluation not in EVALUATIONS:
            raise ValueError(f"evaluation must be one of {EVALUATIONS}, got {evaluation!r}")
        self.arm = arm
        self.evaluation = evaluation
        self.reference = AnchoredReference()
        self._zero = np.zeros(arm.n)

    def set_reference(self, reference: JointReference, relative: bool) -> None:
        self.reference.set(reference, relative)

    def new_run(self) -> None:
        """The states' time base restarted: a relative reference starts again at the next state."""
        self.reference.new_run()

    def compute(self, stamp_ns: int, q, qd) -> np.ndarray:
        """P for the state (q, qd) at ``stamp_ns`` under the configured evaluation."""
        if not self.reference.ready:
            return self.arm.inverse_dynamics(q, qd, self._zero)
        qs, qds, qdds = self.reference.sample(stamp_ns)
        if self.evaluation == "desired":
            return self.arm.inverse_dynamics(qs, qds, qdds)
        return self.arm.inverse_dynamics(q, qd, qdds)

    def step(self, stamp_ns: int, q, qd) -> np.ndarray:
        """One accepted state: anchors a relative reference at the run's first state, then P."""
        self.reference.anchor(stamp_ns)
        return self.compute(stamp_ns, q, qd)
