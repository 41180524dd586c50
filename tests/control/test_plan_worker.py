"""A plan beside the loop (gsmpc/control/plan_worker.py): when the loop may use it, in simulated
time (a fixed latency, or the plan's own wall time), the stall past a fixed latency, the build's
error handed to the loop's thread."""

import threading
import time

import pytest

from gsmpc.control.plan_worker import PLANNING_MODES, Pending
from gsmpc.control.trajectory import PlanError

TS = 0.02


def ticks_until_ready(p: Pending, limit: int = 10_000) -> int:
    for _ in range(limit):
        p.tick()
        if p.ready():
            return p.steps
    raise AssertionError("never ready")


def test_a_fixed_latency_is_ready_at_its_step_and_never_earlier():
    go = threading.Event()
    p = Pending(lambda: go.wait(5) and "plan", TS, latency=0.1)
    seen = []
    for _ in range(4):
        p.tick()
        seen.append(p.ready())
    assert seen == [False] * 4 and not p.done  # 0.02 .. 0.08 s: not yet, and no waiting for the build
    go.set()
    p.tick()
    assert p.ready() and p.steps == 5 and p.result() == "plan"  # 5 * 0.02 s = 0.1 s


def test_a_plan_slower_than_its_fixed_latency_stalls_the_loop_and_says_how_long():
    p = Pending(lambda: time.sleep(0.2) or 7, TS, latency=0.0)
    t0 = time.perf_counter()
    assert p.ready()  # latency 0: the very step it was asked in
    waited = time.perf_counter() - t0
    assert p.result() == 7 and p.stall == pytest.approx(waited, abs=0.02) and p.stall > 0.1


def test_a_fast_plan_within_its_latency_stalls_nothing():
    p = Pending(lambda: 1, TS, latency=0.06)
    while not p.done:
        time.sleep(0.001)
    assert ticks_until_ready(p) == 3 and p.stall == 0.0


def test_in_real_time_the_plan_is_ready_at_the_first_step_past_its_wall_time():
    p = Pending(lambda: time.sleep(0.15) or "x", TS)  # the loop ticks far faster than real time
    steps = ticks_until_ready(p)
    assert p.result() == "x" and p.wall >= 0.15
    assert (steps - 1) * TS < p.wall <= steps * TS + 1e-9  # not a period earlier, not one later
    assert p.stall == 0.0  # keeping pace with the planner is the simulation's, not a stall


def test_in_real_time_the_loop_waits_only_as_far_as_it_is_ahead_of_the_wall_clock():
    go = threading.Event()
    p = Pending(lambda: go.wait(5), TS)
    assert p.wall is None  # not done
    p.tick()  # 0.02 s simulated, a few microseconds of wall time
    t0 = time.perf_counter()
    assert not p.ready()
    waited = time.perf_counter() - t0
    assert 0.01 < waited < 1.0 and p.wall is None  # about the 0.02 s it was ahead, not the plan's 5 s
    assert p.paced == pytest.approx(waited, abs=0.005) and p.stall == 0.0  # the simulated clock's, booked apart
    go.set()


def test_the_waits_for_the_wall_clock_add_up():
    go = threading.Event()
    p = Pending(lambda: go.wait(5), TS)
    t0 = time.perf_counter()
    for _ in range(3):  # three periods, each waited for
        p.tick()
        assert not p.ready()
    total = time.perf_counter() - t0
    assert 0.03 < p.paced <= total  # more than one period's wait: they add up
    go.set()


def test_in_real_time_a_loop_slower_than_the_wall_clock_never_waits():
    go = threading.Event()
    p = Pending(lambda: go.wait(5), TS)
    time.sleep(0.05)  # the wall clock ahead of the 0.02 s simulated below
    p.tick()
    t0 = time.perf_counter()
    assert not p.ready() and time.perf_counter() - t0 < 1.0  # not the plan's 5 s
    go.set()


def test_the_builds_error_reaches_the_loop_and_a_result_is_not_read_early():
    go = threading.Event()

    def fail():
        go.wait(5)
        raise PlanError("IPOPT failed")

    p = Pending(fail, TS, latency=0.0)
    with pytest.raises(RuntimeError, match="^the plan is still being computed$"):
        p.result()
    go.set()
    assert p.ready()
    with pytest.raises(PlanError, match="IPOPT failed"):
        p.result()


def test_the_thread_is_a_named_daemon():
    go = threading.Event()
    Pending(go.wait, TS)
    (t,) = [t for t in threading.enumerate() if t.name == "gsmpc-plan"]
    assert t.daemon
    go.set()
    t.join(5)


@pytest.mark.parametrize("Ts, latency, message", [(0.0, None, "Ts > 0"), (float("nan"), None, "Ts > 0"),
                                                  (TS, -0.1, "latency must be None"),
                                                  (TS, float("inf"), "latency must be None")])
def test_bad_arguments_are_refused(Ts, latency, message):
    with pytest.raises(ValueError, match=message):
        Pending(lambda: None, Ts, latency)


def test_the_modes():
    assert PLANNING_MODES == ("inline", "background")
