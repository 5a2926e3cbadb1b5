"""Real time: the honest clock, the tracker beside slow planners, and stopping as an input.

Nothing here measures speed: a planner is made slow *by construction* (a hook that sleeps or
runs a long IPOPT solve at the start of every planning pass), and the tests count cycles,
plans and solver evaluations.
"""

from __future__ import annotations

import dataclasses
import os
import signal
import threading
import time
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from gocmpc.backends.kinematic import KinematicWorld
from gocmpc.ir.compile import compile_spec
from gocmpc.mpc.controller import Controller
from gocmpc.mpc.runner import record, run_episode
from gocmpc.mpc.stop import INTERRUPTED, StopRequest, stop_on_sigint
from gocmpc.spec.loader import load_spec

SPECS = Path(__file__).resolve().parents[2] / "specs"


@pytest.fixture(scope="module")
def stacking():
    return compile_spec(load_spec(SPECS / "block_stacking.yaml"))


class _SlowObjective(ca.Callback):
    """An objective that sleeps on every evaluation: IPOPT solves with it take seconds."""

    def __init__(self, pause: float):
        ca.Callback.__init__(self)
        self.pause = pause
        self.evals = 0
        self.construct("slow_objective", {"enable_fd": True})

    def get_n_in(self):
        return 1

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(2, 1)

    def eval(self, arg):
        self.evals += 1
        time.sleep(self.pause)
        x = np.asarray(arg[0]).ravel()
        return [float(np.sum((x - 1.0) ** 2) + np.sum(np.cos(3.0 * x)))]


class LongSolve:
    """A plan hook that runs one long IPOPT solve (about 200 objective evaluations of
    ``pause`` s each when left alone) and records how it ended."""

    def __init__(self, pause: float = 0.02):
        self.objective = _SlowObjective(pause)
        x = ca.MX.sym("x", 2)
        self.solver = ca.nlpsol("long", "ipopt", {"x": x, "f": self.objective(x)}, {
            "ipopt.print_level": 0, "print_time": 0, "ipopt.sb": "yes",
            "ipopt.max_iter": 500, "ipopt.hessian_approximation": "limited-memory",
            "ipopt.tol": 1e-12})
        self.entered = threading.Event()
        self.finished = threading.Event()
        self.status: str | None = None
        self.calls = 0

    def __call__(self) -> None:
        self.calls += 1
        if self.calls < 3:  # let a few cycles run first
            return
        self.entered.set()
        self.solver(x0=np.full(2, -1.2))
        self.status = self.solver.stats()["return_status"]
        self.finished.set()


def test_a_long_ipopt_solve_does_not_swallow_ctrl_c():
    # CasADi catches the KeyboardInterrupt raised inside IPOPT and returns a failed solve;
    # the stop request is recorded before the raise, so the interrupt is not lost
    hook = LongSolve()
    hook.calls = 2
    stop = StopRequest()
    threading.Thread(target=lambda: (hook.entered.wait(30), time.sleep(0.2),
                                     os.kill(os.getpid(), signal.SIGINT)), daemon=True).start()
    with stop_on_sigint(stop):
        try:
            hook()
        except KeyboardInterrupt:
            pass
    assert stop.requested and stop.reason == INTERRUPTED
    assert hook.status != "Solve_Succeeded"
    assert hook.objective.evals < 100  # aborted, far from the ~200 of a whole solve


def test_ctrl_c_during_a_long_ipopt_solve_ends_a_deterministic_run(stacking):
    """Planners inside the cycle (sync mode): the interrupt lands in IPOPT in the main
    thread; the run still ends there, with every agent stopped and every cycle logged."""
    hook = LongSolve()
    stop = StopRequest()
    world = KinematicWorld()
    logged = []
    threading.Thread(target=lambda: (hook.entered.wait(60), time.sleep(0.2),
                                     os.kill(os.getpid(), signal.SIGINT)), daemon=True).start()
    with stop_on_sigint(stop):
        r = run_episode(stacking, world, time_limit=30, planners="sync", stop=stop,
                        plan_hook=hook, on_cycle=lambda o, c: logged.append(record(o, c)))
    assert r.stopped and r.reason == INTERRUPTED and not r.success
    assert hook.status != "Solve_Succeeded" and hook.objective.evals < 100
    assert hook.calls == 3  # no cycle (and no solve) after the stop
    assert len(logged) == r.cycles == 3  # the interrupted cycle finished and is logged
    assert all(a.command is None for a in world.agents.values())  # close() stopped them


@pytest.mark.slow
def test_a_stop_during_a_long_planner_solve_ends_the_run_before_the_solve(stacking):
    """Planners beside the tracker: a stop request from another thread ends the run while
    the planner is still inside its IPOPT solve."""
    hook = LongSolve(pause=0.05)  # about 10 s when left alone
    stop = StopRequest()
    world = KinematicWorld()
    logged = []
    threading.Thread(target=lambda: (hook.entered.wait(60), time.sleep(0.2),
                                     stop.request("protective stop (test)")),
                     daemon=True).start()
    r = run_episode(stacking, world, time_limit=60, clock="honest", planners="thread",
                    stop=stop, plan_hook=hook, on_cycle=lambda o, c: logged.append(c))
    assert not hook.finished.is_set()  # the run did not wait for the solve
    assert r.stopped and r.reason == "protective stop (test)"
    assert len(logged) == r.cycles > 0
    assert all(a.command is None for a in world.agents.values())
    hook.finished.wait(60)  # let the worker thread end before the next test


@pytest.mark.slow
def test_the_tracker_answers_every_cycle_while_the_planner_is_slow(stacking):
    pause = 1.0  # s of wall (hence simulated) time per planning pass
    logged = []
    r = run_episode(stacking, KinematicWorld(), time_limit=4.0, clock="honest",
                    planners="thread", plan_hook=lambda: time.sleep(pause),
                    on_cycle=lambda o, c: logged.append((o, c)))
    assert not r.success and r.reason.startswith("time limit reached")
    # a plan takes at least `pause` of simulated time (the honest clock charges it) ...
    assert 1 <= r.plans <= 4.0 / pause + 2
    # ... while the tracker answered every observation, with no waypoint or timing work
    assert r.cycles >= 3 * r.plans
    for obs, c in logged:
        assert set(c.commands) == set(obs.agents)
        assert all(np.all(np.isfinite(cmd.positions)) for cmd in c.commands.values())
        assert c.times["waypoints"] == 0.0 and c.times["timing"] == 0.0
    assert max(r.plan_ages) >= pause
    # and the arms moved on the old plan meanwhile
    assert r.path_length > 0.2


def test_the_newest_compatible_plan_is_followed(stacking):
    world = KinematicWorld()
    obs = world.start(stacking.sample_scene(0))
    tracker = Controller(stacking, external=True)
    planner = Controller(stacking)
    planner.prepare(obs)
    old = planner.plan(tracker.request(obs))
    world.advance(0.3)
    newer = planner.plan(tracker.request(world.observe()))
    assert newer.seq > old.seq
    assert tracker.adopt(old) and tracker.adopt(newer)
    r = tracker.step(world.observe())
    assert r.plan == newer.seq and r.plan_age == pytest.approx(0.0)
    # a plan that gives a subtask already under way to another agent is refused
    sid, agent = next(iter(newer.assignment.items()))
    other = next(a for a in stacking.agent_names if a != agent)
    tracker.locked.add(sid)
    clash = dataclasses.replace(newer, seq=newer.seq + 1,
                                assignment={**newer.assignment, sid: other})
    assert not tracker.adopt(clash)
    assert tracker.step(world.observe()).plan == newer.seq


@pytest.mark.slow
def test_a_plan_that_runs_out_stops_the_agent_and_is_reported(stacking):
    """Planners inside the cycle on the honest clock: a cycle slower than the horizon
    (0.5 s) leaves the arms at the end of their last command."""
    calls = []

    def slow():
        calls.append(1)
        if len(calls) in (5, 6):
            time.sleep(0.8)

    r = run_episode(stacking, KinematicWorld(), time_limit=3.0, clock="honest",
                    planners="sync", plan_hook=slow)
    expired = [e for e in r.events if e.kind == "plan_expired"]
    assert expired and {e.agent for e in expired} <= set(stacking.agent_names)
    assert r.plan_expired == len(expired)
    assert sum(r.expired.values()) > 0.2  # at least 0.8 - 0.5 s for some agent
    assert r.summary()["plan_expired"] == len(expired)
    # the run ends at its time limit, and its reason says the planners fell behind
    assert not r.success and r.reason.startswith("time limit")
    assert f"{len(expired)} time(s) an agent ran out of plan" in r.reason


@pytest.mark.slow
def test_deterministic_mode_reproduces_a_run_exactly(stacking):
    """The same seed in sync mode on the frozen clock gives the same run: the same cycles,
    events at the same times and the same commands. Bit-for-bit only up to round-off: the
X
    planners could run apart."""
    def run():
        logged = []
        r = run_episode(stacking, KinematicWorld(), seed=1, time_limit=40,
                        on_cycle=lambda o, c: logged.append(
                            (o.time, {a: cmd.positions.copy() for a, cmd in c.commands.items()},
                             [(e.kind, e.node, e.agent) for e in c.events])))
        return r, logged

    a, la = run()
    b, lb = run()
    assert a.success and b.success
    assert (a.cycles, a.completion_time) == (b.cycles, b.completion_time)
    assert a.path_length == pytest.approx(b.path_length, abs=1e-4)
    assert len(la) == len(lb)
    for (ta, ca_, ea), (tb, cb, eb) in zip(la, lb, strict=True):
        assert ta == tb and ea == eb
        assert all(np.allclose(ca_[k], cb[k], rtol=0.0, atol=1e-4) for k in ca_)


@pytest.mark.slow
def test_honest_clock_with_planners_beside_the_tracker_completes_block_stacking(stacking):
    r = run_episode(stacking, KinematicWorld(), time_limit=40, clock="honest",
                    planners="process")
    assert r.success, r.reason
    assert r.plans > 10 and r.plan_expired == 0
    s = r.summary()
    assert s["clock"] == "honest" and s["planners"] == "process"
    assert 0.0 < s["latency_p50_s"] <= s["latency_p99_s"] <= s["latency_max_s"]
    assert set(s["planner_cpu_s"]) == {"waypoints", "timing"}


@pytest.mark.slow
def test_the_preparation_phase_moves_forward_kinematics_out_of_the_cycle_not_its_result(
        stacking):
    """A controller that prepares each next cycle after its command (the arms' capsules
    along the next linearisation plan) sends the same commands as one that does it all in
    the cycle, and its cycles then linearise nothing themselves."""
    world = KinematicWorld()
    obs = world.start(stacking.sample_scene(0))
    prepared, plain = Controller(stacking), Controller(stacking)
    prepared.prepare(obs)
    plain.prepare(obs)
    inside: list[int] = []
    linearise = prepared.collisions.linearise

    def counted(requests):
        inside.append(len(requests))
        return linearise(requests)

    prepared.collisions.linearise = counted
    in_cycle = 0
    for _ in range(40):
        inside.clear()
        a = prepared.step(obs)
        in_cycle += len(inside)
        b = plain.step(obs)
        for agent, cmd in a.commands.items():
            np.testing.assert_allclose(cmd.positions, b.commands[agent].positions,
                                       rtol=0.0, atol=1e-9)
            assert cmd.gripper == b.commands[agent].gripper
        world.command(a.commands)
        inside.clear()
        prepared.prepare_next()
        assert inside == [len(stacking.agent_names)]  # the preparation linearised every arm
        world.advance(stacking.settings.dt)
        obs = world.observe()
    # only a cold start (the first cycle) linearises inside the cycle
    assert in_cycle <= len(stacking.agent_names)
    assert a.times["prepare"] > 0.0 and a.times["total"] >= a.times["prepare"]


@pytest.mark.slow
def test_a_planner_process_runs_below_the_trackers_priority(stacking):
    from gocmpc.mpc.workers import PLANNER_NICENESS, PlannerWorker

    world = KinematicWorld()
    obs = world.start(stacking.sample_scene(0))
    tracker = Controller(stacking, external=True)
    worker = PlannerWorker(stacking, kind="process")
    try:
        worker.submit(tracker.request(obs), obs.time, prepare=True)
        while not worker.receive(0.1):
            pass
        assert worker.take() is not None
        mine = os.getpriority(os.PRIO_PROCESS, 0)
        assert os.getpriority(os.PRIO_PROCESS, worker._proc.pid) == min(
            mine + PLANNER_NICENESS, 19)
    finally:
        worker.close()


def test_agents_waiting_for_a_slow_planner_are_not_a_stall(stacking):
    """Standing because the plan for the next part has not arrived is waiting, not a stall:
    with the stall test at 20 cycles (1 s) and one planning pass held for 45 of the
    tracker's cycles, the arm waits for longer than that and the run still finishes (the
    pause counted as a stall before, and ended runs that the next plan would have
    finished). The pass is held for cycles, not seconds: on a loaded machine 2.6 s were
    fewer than the stall test's 20 cycles."""
    run = dataclasses.replace(stacking.settings.run, stall_factor=1, max_infeasible_cycles=20)
    goc = dataclasses.replace(stacking, settings=dataclasses.replace(stacking.settings, run=run))
    calls = []
    waiting = []

    def slow_once():
        calls.append(1)
        if len(calls) == 3:
            start, until = len(waiting), time.monotonic() + 60.0
            while len(waiting) < start + 45 and time.monotonic() < until:
                time.sleep(0.005)

    r = run_episode(goc, KinematicWorld(), time_limit=6.0, clock="honest", planners="thread",
                    plan_hook=slow_once, on_cycle=lambda o, c: waiting.append(bool(c.waiting)))
    longest = current = 0
    for w in waiting:
        current = current + 1 if w else 0
        longest = max(longest, current)
    assert longest > 20  # the arm stood waiting for longer than the stall test allows
    # ... and the run went on to its time limit (or the end) instead of stopping as a stall
    assert r.success or r.reason.startswith("time limit reached"), r.reason
    assert len(waiting) > waiting.index(True) + longest + 20
