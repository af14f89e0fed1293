"""Load shedding for live synthesis: when the machine cannot keep up, do less work instead of queueing.

A :class:`~vsynth.live.synthesiser.LiveSynthesiser` given a :class:`ShedPolicy` keeps, with its injectable
clock, how long each kind of work takes per unit (:attr:`ShedController.cost`: seconds per distance
(target row x example), per Viterbi row, per greedy row, per MLPG solve of a window; an estimate goes up
at once when a step was slower and comes down by ``release`` per push).  Before the search of every push
it predicts, for each *level* of :data:`SHED_STEPS`, when the push's frames would be decided, and takes
the lowest level whose prediction keeps the *delay* (decision time minus the time the push's audio
arrived) within the budget.  Each level keeps the steps of the levels below it:

1. ``frames`` - only the newest decided frame of a push is rendered (one MLPG solve per push instead of
   one per frame; the other frames take their positions from that solve and are marked ``skipped``, so
   consumers neither draw nor send them);
2. ``search`` - a coarse search: fewer units (every ``unit_stride``-th unit of the frame's phone) and a
   narrower beam (the ``beam_fraction`` best states of the accumulated row, and only the states they
   reach, get distances);
3. ``lag`` - the fixed lag is advanced without the full search: the frames waiting for the lag are
   decided at once and each new frame takes the best successor of the previous state (no Viterbi).

When nothing fits, level 3.  The costs are per unit of work, the same at every level, so a slow step seen
at one level predicts the others, and full quality returns as soon as the costs come down.  The delay
can exceed the budget only by what the estimates missed (a step slower than ever seen before; the first
pushes, before anything was measured).  Every shed step is counted per frame
(:attr:`ShedController.counts`).  Nothing here reads a clock: the synthesiser passes the times.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vsynth.errors import ParameterError

__all__ = ["COSTS", "SHED_STEPS", "ShedController", "ShedPolicy", "ShedStep", "reachable"]


@dataclass(frozen=True)
class ShedStep:
    """One way of doing less, entered at ``level`` (see module doc)."""

    name: str
    level: int
    summary: str


SHED_STEPS = (
    ShedStep("frames", 1, "frames not rendered (one MLPG solve per push)"),
    ShedStep("search", 2, "frames searched coarsely (fewer units, narrower beam)"),
    ShedStep("lag", 3, "frames decided without the full search (lag advanced)"),
)
"""The shed steps in the order they are taken; level ``n`` applies every step with ``level <= n``."""

MAX_LEVEL = max(s.level for s in SHED_STEPS)


@dataclass(frozen=True)
class ShedPolicy:
    """When and how much to shed.

    Parameters
    ----------
    budget_s : float
        Largest delay (s) between the audio of a push arriving and its frames being decided (0.01-5).
    release : float
        Fraction by which a cost estimate comes down per push towards a cheaper measurement (0-1];
        it goes up at once.
    unit_stride : int
        Level 2 keeps every ``unit_stride``-th unit of a phone (1-50).
    beam_fraction : float
        Level 2 keeps this fraction of the states (the best accumulated ones) and what they reach (0-1].
    """

    budget_s: float = 0.1
    release: float = 0.2
    unit_stride: int = 3
    beam_fraction: float = 0.125

    def __post_init__(self):
        checks = (("budget_s", self.budget_s, 0.01, 5.0), ("release", self.release, 1e-6, 1.0),
                  ("unit_stride", self.unit_stride, 1, 50), ("beam_fraction", self.beam_fraction, 1e-6, 1.0))
        for name, value, lo, hi in checks:
            if not lo <= value <= hi:
                raise ParameterError(f"{name}={value} is outside the allowed range {lo:g}-{hi:g}")


COSTS = ("distances", "viterbi", "greedy", "mlpg")
"""The kinds of work whose cost per unit is learnt: a distance (target row x example), a Viterbi row, a
greedy row, an MLPG solve (of ``mlpg_window`` frames; a longer one counts in proportion)."""


class ShedController:
    """The cost estimates, the level choice and the shed counts of a :class:`ShedPolicy` (module doc)."""

    def __init__(self, policy: ShedPolicy):
        self.policy = policy
        self.level = 0
        self.cost = dict.fromkeys(COSTS, 0.0)
        self.beam_share = 1.0  # share of the coarse examples the beam keeps (learnt; 1 until seen)
        self.counts = {s.name: 0 for s in SHED_STEPS}
        self.pushes = [0] * (MAX_LEVEL + 1)  # pushes run at each level
        self.late_pushes = 0  # pushes whose delay exceeded the budget anyway
        self.max_delay_s = 0.0

    def learn(self, kind: str, seconds: float, units: float) -> None:
        """``units`` of work of ``kind`` (one of :data:`COSTS`) took ``seconds``."""
        if units <= 0:
            return
        c = seconds / units
        old = self.cost[kind]
        self.cost[kind] = c if c > old else old + self.policy.release * (c - old)

    def choose(self, waited_s: float, predicted_s) -> int:
        """The lowest level whose predicted work (``predicted_s[level]``, s) still decides the frames
        within the budget of audio that has already waited ``waited_s``; the highest when none does."""
        b = self.policy.budget_s
        level = next((lv for lv, p in enumerate(predicted_s) if waited_s + p <= b), MAX_LEVEL)
        self.level = level
        self.pushes[level] += 1
        return level

    def after(self, delay_s: float) -> None:
        """Account a finished push whose frames were decided ``delay_s`` after its audio arrived."""
        self.max_delay_s = max(self.max_delay_s, delay_s)
        self.late_pushes += delay_s > self.policy.budget_s

    def count(self, level: int, *, frames: int, skipped: int) -> None:
        """Count the shed steps of ``frames`` frames decided at ``level`` (``skipped`` of them not rendered)."""
        for s in SHED_STEPS:
            if level >= s.level:
                self.counts[s.name] += skipped if s.name == "frames" else frames

    def summary(self) -> str:
        """``"shed: 12 frames not rendered (...), ..."``, or ``"nothing shed"``."""
        if not any(self.counts.values()):
            return "nothing shed"
        return "shed: " + ", ".join(f"{self.counts[s.name]} {s.summary}" for s in SHED_STEPS if self.counts[s.name])


def reachable(T: np.ndarray, start: np.ndarray, steps: int) -> np.ndarray:
    """The states reachable from ``start`` [shape=(N,)], bool, in at most ``steps`` transitions of ``T``
    [shape=(N, N)], bool."""
    allowed = start.copy()
    for _ in range(max(int(steps), 1)):
        grown = allowed | T[allowed].any(0)
        if (grown == allowed).all():
            break
        allowed = grown
    return allowed
