"""Triggers: when an action fires and how far the loop may advance before it."""

import pytest
from hypothesis import given
from hypothesis import strategies as st

from particle_lattice.coupling.triggers import TIME_TOLERANCE, AtTimes, Every, Never, OnEvent


@given(period=st.integers(1, 50), phase=st.integers(0, 30), start=st.integers(0, 200))
def test_every_fires_exactly_at_its_steps_and_next_step_finds_them(period, phase, start):
    t = Every(period, phase)
    fired = [s for s in range(start, start + 300) if t.fires(s, 0.0, 1.0)]
    assert fired == [
        s for s in range(start, start + 300) if s > phase and (s - phase) % period == 0
    ]
    nxt = t.next_step(start, 0.0, 1.0)
    assert nxt > start
    assert t.fires(nxt, 0.0, 1.0)
    assert not any(t.fires(s, 0.0, 1.0) for s in range(start + 1, nxt))


@given(times=st.lists(st.floats(0.001, 10.0), min_size=1, max_size=8), dt=st.floats(1e-3, 0.3))
def test_at_times_fires_at_the_first_step_reaching_each_time_and_only_there(times, dt):
    trig = AtTimes(tuple(times))
    step, fired = 0, []
    while True:
        nxt = trig.next_step(step, step * dt, dt)
        if nxt > 10**6:
            break
        step = nxt
        assert trig.fires(step, step * dt, dt)
        fired.append(step)
    eps = TIME_TOLERANCE * dt
    # every time is reached by exactly one fired step, the first whose end passes it
    for t in times:
        owners = [s for s in fired if (s - 1) * dt + eps < t <= s * dt + eps]
        assert len(owners) == 1
    # and every fired step owns a time
    for s in fired:
        assert any((s - 1) * dt + eps < t <= s * dt + eps for t in times)


def test_on_event_checks_at_its_interval():
    seen = []
    trig = OnEvent(lambda view: seen.append(view) or True, check_every=10)
    assert trig.next_step(3, 0.0, 1.0) == 10
    assert not trig.fires(5, 0.0, 1.0, "v")
    assert trig.fires(20, 0.0, 1.0, "v")
    assert seen == ["v"]


def test_never_and_validation():
    assert not Never().fires(10, 1.0, 0.1)
    assert Never().next_step(10, 1.0, 0.1) > 10**15
    with pytest.raises(ValueError, match="Every.steps"):
        Every(0)
    with pytest.raises(ValueError, match="AtTimes.times"):
        AtTimes((float("nan"),))
    with pytest.raises(ValueError, match="OnEvent.predicate"):
        OnEvent(3)
