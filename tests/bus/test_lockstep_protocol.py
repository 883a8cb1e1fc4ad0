"""The lockstep protocol between real nodes on a real router, without a sim process.

A coordinator (:class:`bridge.sim.lockstep.LockstepCoordinator` on a node of its own, as the sim
runs it) releases ticks; participant ``echo`` answers every gripper state it is delivered with a
gripper event from its subscriber callback, and participant ``listener`` records at which release
it is delivered each event. A message published while a release's samples are delivered is sent at
that tick: it must carry the tick's stamp and reach the others at the next release, every time.
(Stamped with the previous tick, it was taken at the next release or at this one, depending on the
wall time of the hop: a tournament's reruns differed by that.)
"""

from __future__ import annotations

import sys
import threading
import time
from typing import Callable

import pytest

from bridge.sim.lockstep import LockstepCoordinator
from pickbus.bus import keys
from pickbus.bus.config import BusConfig, free_port
from pickbus.bus.node import Node
from pickbus.testing.procs import Proc, start_proc
from pickbus.v1 import gripper_pb2, robot_pb2

ARM = "blue"
TICKS_NS = [n * 2_000_000 for n in range(1, 31)]   # 2 ms steps, 60 ms of sim time


def test_what_a_handler_publishes_during_delivery_is_stamped_with_the_released_tick(
        bus: BusConfig, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("PICKBUS_CLOCK", "lockstep")
    monkeypatch.setenv("PICKBUS_LOCKSTEP_PARTICIPANTS", "echo,listener")
    with Node("sim", bus, clock=False) as sim, Node("echo", bus) as echo, Node("listener", bus) as listener:
        if echo.lockstep is None or listener.lockstep is None:
            pytest.fail("PICKBUS_CLOCK=lockstep with both names listed must make both nodes participants")
        coord = LockstepCoordinator(sim, ("echo", "listener"))
        stop = threading.Event()
        if not coord.wait_joined(stop, 10.0):
            pytest.fail("the participants never sent their first Done marker")
        events = echo.publisher(keys.GRIPPER_EVENTS, gripper_pb2.GripperEvent, arm=ARM)
        answered: list[int] = []   # the tick echo's clock read when it answered

        def answer(s: robot_pb2.GripperState) -> None:
            answered.append(echo.clock.now_ns())
            events.put(gripper_pb2.GripperEvent(kind=gripper_pb2.GripperEvent.GRASPED, width=s.width))

        echo.subscribe(keys.GRIPPER_STATE, robot_pb2.GripperState, answer, arm=ARM)
        got: list[tuple[int, int]] = []   # (event stamp, listener's tick when delivered)
        listener.subscribe(keys.GRIPPER_EVENTS, gripper_pb2.GripperEvent,
                           lambda e: got.append((e.header.stamp_ns, listener.clock.now_ns())), arm=ARM)
        state = sim.publisher(keys.GRIPPER_STATE, robot_pb2.GripperState, arm=ARM)
        time.sleep(0.5)   # the subscriptions reach the router
        for t in TICKS_NS:
            sim.clock.update(t)
            state.put(robot_pb2.GripperState(width=0.04))   # stamped t: the sim's own, delivered at t
            coord.release(t, stop)
        coord.release(TICKS_NS[-1] + 2_000_000, stop)   # delivers what was sent at the last tick
        stop.set()

    assert answered == TICKS_NS, "echo must be delivered each tick's state at that tick"
    stamps = [s for s, _ in got]
    assert stamps == TICKS_NS, ("an event published while tick t is delivered must be stamped t "
                                f"(first stamps {stamps[:4]}, ticks {TICKS_NS[:4]})")
    taken = [at for _, at in got]
    assert taken == [t + 2_000_000 for t in TICKS_NS], "each event must reach the listener at the next release"


def _router(endpoint: str) -> Proc:
    return start_proc("router-lockstep", [sys.executable, "-m", "pickbus.cli.main", "router", "--listen", endpoint])


def _until(what: str, ok: Callable[[], bool], timeout_s: float, step: Callable[[], None]) -> None:
    deadline = time.monotonic() + timeout_s
    while not ok():
        if time.monotonic() > deadline:
            pytest.fail(f"{what} within {timeout_s} s")
        step()


def test_a_participant_that_outlives_a_router_restart_rejoins_the_barrier(monkeypatch: pytest.MonkeyPatch) -> None:
    """A router restart makes every token vanish and come back: the coordinator drops the participant
    (its token vanished) and must take it back when its token returns and it answers a release. (It
    ignored the markers of a process whose token had once vanished: after the fault bench's router
    restart the match went on without perception, the referee and the gripper in the barrier, and a
    strategy awaiting the gripper's answer was dropped after the grace, again and again.)"""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    monkeypatch.setenv("PICKBUS_CLOCK", "lockstep")
    monkeypatch.setenv("PICKBUS_LOCKSTEP_PARTICIPANTS", "p")
    bus = BusConfig(cell="lockstep-router-restart", connect=(endpoint,))
    router = _router(endpoint)
    try:
        with Node("sim", bus, clock=False) as sim, Node("p", bus) as p:
            if p.lockstep is None:
                pytest.fail("PICKBUS_CLOCK=lockstep with p listed must make p a participant")
            coord = LockstepCoordinator(sim, ("p",), grace_s=60.0)
            stop = threading.Event()
            if not coord.wait_joined(stop, 30.0):
                pytest.fail("p never sent its first Done marker")
            tick = iter(range(2_000_000, 10**12, 2_000_000))

            def release() -> None:
                t = next(tick)
                sim.clock.update(t)
                coord.release(t, stop)
                time.sleep(0.05)

            release()
            assert coord.barrier == ["p"]
            assert router.stop() == 0
            _until("p dropped when its token vanished", lambda: coord.barrier == [], 30.0, lambda: time.sleep(0.1))
            router = _router(endpoint)
            _until("p back in the barrier after the router restart", lambda: coord.barrier == ["p"], 60.0, release)
            release()   # and the clock waits for it again: this release returns once p is done with it
            assert coord.barrier == ["p"] and coord.summary()["dropped"] == {"p": 1}
            stop.set()
    finally:
        router.stop()


def test_the_coordinator_takes_the_sent_keys_while_other_threads_put(bus: BusConfig) -> None:
    """The sim's status and camera threads put while its loop takes the keys sent in a step (a set
    iterated as another thread added to it ended a course match: RuntimeError in ``due``)."""
    with Node("sim", bus, clock=False) as sim:
        sim.sent_keys = set()
        want = {f"k/{t}/{i}" for t in range(4) for i in range(5000)}
        def put(t: int) -> None:
            for i in range(5000):
                sim.note_sent(f"k/{t}/{i}")

        threads = [threading.Thread(target=put, args=(t,)) for t in range(4)]
        for th in threads:
            th.start()
        got: set[str] = set()
        while any(th.is_alive() for th in threads):
            got |= sim.take_sent_keys()
        for th in threads:
            th.join()
        got |= sim.take_sent_keys()
    assert got == want, f"{len(want - got)} keys lost"


def test_a_sample_put_without_wake_calls_for_no_barrier_step(bus: BusConfig) -> None:
    """The sim's periodic gripper and motion state (``put(wake=False)``: nothing in it changed) is not among
    the keys a step sent, so a wait on the key makes no barrier step for it; a change (``wake``, the
    default) is."""
    with Node("sim", bus, clock=False) as sim:
        sim.sent_keys = set()
        state = sim.publisher(keys.GRIPPER_STATE, robot_pb2.GripperState, arm=ARM)
        state.put(robot_pb2.GripperState(width=0.04), wake=False)
        assert sim.take_sent_keys() == set()
        state.put(robot_pb2.GripperState(width=0.04, is_grasped=True))
        assert sim.take_sent_keys() == {state.key}


def test_the_periodic_state_grid_point_after_a_time() -> None:
    """A poll that read the arm at each periodic motion state ends its wait at the grid's next point."""
    from pickbus.bus.lockstep import STATE_HZ, next_state_ns

    grid = int(round(1e9 / STATE_HZ))
    assert next_state_ns(0) == grid
    assert next_state_ns(grid - 1) == grid
    assert next_state_ns(grid) == 2 * grid   # on a point: the next one (its own state is in hand)
    assert next_state_ns(7 * grid + 2_000_000) == 8 * grid
