"""When things happen: triggers for output, diagnostics, coupling and scene events.

A trigger answers two questions about the step count ``n`` and time ``t`` of a run: does it fire
now (`fires`), and what is the next step at which it may fire (`next_step`), so a loop can
advance the solid in one call up to there. Triggers are small frozen dataclasses; they hold no
run state.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

__all__ = ["AtTimes", "Every", "Never", "OnEvent", "Trigger"]

NEVER = 1 << 62  # a step count no run reaches


class Trigger:
    """Base of the triggers: ``fires(step, time, dt, view)`` and ``next_step(step, time, dt)``."""

    def fires(self, step: int, time: float, dt: float, view=None) -> bool:
        """Whether the trigger fires after step ``step`` at time ``time`` [s] (step ``dt``)."""
        raise NotImplementedError

    def next_step(self, step: int, time: float, dt: float) -> int:
        """The next step count (> ``step``) at which the trigger may fire."""
        raise NotImplementedError


@dataclass(frozen=True)
class Never(Trigger):
    """A trigger that never fires."""

    def fires(self, step, time, dt, view=None) -> bool:  # noqa: D102
        return False

    def next_step(self, step, time, dt) -> int:  # noqa: D102
        return NEVER


@dataclass(frozen=True)
class Every(Trigger):
    """Fires every ``steps`` steps (at step counts ``phase + k steps``, ``k >= 1``)."""

    steps: int
    phase: int = 0

    def __post_init__(self):
        if int(self.steps) != self.steps or self.steps < 1:
            raise ValueError(f"Every.steps must be an integer >= 1, got {self.steps!r}")
        if int(self.phase) != self.phase or self.phase < 0:
            raise ValueError(f"Every.phase must be an integer >= 0, got {self.phase!r}")

    def fires(self, step, time, dt, view=None) -> bool:  # noqa: D102
        return step > self.phase and (step - self.phase) % self.steps == 0

    def next_step(self, step, time, dt) -> int:  # noqa: D102
        if step < self.phase + self.steps:
            return self.phase + self.steps
        return step + self.steps - (step - self.phase) % self.steps


#: A time counts as reached by a step that ends within this fraction of a step before it: the
#: simulated time is a sum of steps, whose round-off grows with the step count.
TIME_TOLERANCE = 1e-3


@dataclass(frozen=True)
class AtTimes(Trigger):
    """Fires at the first step that reaches each of the given times [s] (sorted, finite).

    A step ending within ``TIME_TOLERANCE`` of a step before a time reaches it (round-off).
    """

    times: tuple[float, ...]

    def __post_init__(self):
        times = tuple(float(t) for t in self.times)
        if not all(math.isfinite(t) for t in times):
            raise ValueError(f"AtTimes.times must be finite [s], got {self.times!r}")
        object.__setattr__(self, "times", tuple(sorted(times)))

    def fires(self, step, time, dt, view=None) -> bool:  # noqa: D102
        # the step that ends at ``time`` reached T if time - dt < T <= time (with round-off)
        eps = TIME_TOLERANCE * dt
        return any(time - dt + eps < t <= time + eps for t in self.times)

    def next_step(self, step, time, dt) -> int:  # noqa: D102
        eps = TIME_TOLERANCE * dt
        for t in self.times:
            if t > time + eps:
                return step + max(1, math.ceil((t - time) / dt - TIME_TOLERANCE))
        return NEVER


@dataclass(frozen=True)
class OnEvent(Trigger):
    """Fires when ``predicate(view)`` is true, checked every ``check_every`` steps.

    ``view`` is the simulation's read-only view (`coupling.simulation.SimulationView`).
    """

    predicate: Callable
    check_every: int = 100

    def __post_init__(self):
        if not callable(self.predicate):
            raise ValueError("OnEvent.predicate must be callable: predicate(view) -> bool")
        if int(self.check_every) != self.check_every or self.check_every < 1:
            raise ValueError(
                f"OnEvent.check_every must be an integer >= 1, got {self.check_every!r}"
            )

    def fires(self, step, time, dt, view=None) -> bool:  # noqa: D102
        return step % self.check_every == 0 and bool(self.predicate(view))

    def next_step(self, step, time, dt) -> int:  # noqa: D102
        return step + self.check_every - step % self.check_every
