"""Test helpers for the step controller: straight-walk plans with alternating legs."""
from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any, TypeVar

from common.model.messages import Feet, Foot, Pose, Step, StepPlan
from common.pluginlib.params import ParameterSet
from services.step_control.controller_plugins import SimulatedWalkingController

T = TypeVar("T")

STRIDE = 0.25
SEPARATION = 0.22


def straight_plan(n: int, first_index: int = 0, x0: float = 0.0, y0: float = 0.0, first_leg: str = "left",
                  duration: float = 0.63, plan_id: str = "walk", start: Feet | None = None) -> StepPlan:
    """A straight walk along +x: step k puts its foot 0.25 m further forward than the previous step."""
    stance = Feet(Foot("left", Pose.from_xyz_rpy(x0, y0 + SEPARATION / 2)),
                 Foot("right", Pose.from_xyz_rpy(x0, y0 - SEPARATION / 2)))
    steps = []
    leg = first_leg
    for k in range(n):
        y = y0 + (SEPARATION / 2 if leg == "left" else -SEPARATION / 2)
        steps.append(Step(index=first_index + k, foot=Foot(leg, Pose.from_xyz_rpy(x0 + STRIDE * (k + 1), y)),
                          step_duration=duration))
        leg = "right" if leg == "left" else "left"
    last = steps[-1].foot.pose.x
    goal = Feet(Foot("left", Pose.from_xyz_rpy(last, y0 + SEPARATION / 2)),
                Foot("right", Pose.from_xyz_rpy(last, y0 - SEPARATION / 2)))
    return StepPlan(id=plan_id, start=start or stance, goal=goal, steps=steps)


def simulated(**simulation) -> SimulatedWalkingController:
    """A simulated walking controller with these ``simulation`` parameters (speed_factor, seed, landing, ...)."""
    sim = SimulatedWalkingController("sim")
    sim.initialize(ParameterSet("t", {"simulation": simulation}))
    return sim


def call(session, key: str, request, timeout: float = 5.0, raw: bytes | None = None,
         encoding: str = "application/msgpack") -> tuple[bool, dict]:
    """One get with a msgpack request (or ``raw`` bytes): (ok, decoded reply or error body)."""
    import msgpack
    import zenoh

    payload = raw if raw is not None else msgpack.packb(request)
    replies = list(session.get(key, payload=payload, encoding=zenoh.Encoding(encoding), timeout=timeout))
    assert len(replies) == 1, f"expected one reply from {key}, got {len(replies)}"
    r = replies[0]
    if r.ok is not None:
        return True, msgpack.unpackb(r.ok.payload.to_bytes())
    body = r.err.payload.to_bytes()
    try:
        return False, msgpack.unpackb(body)
    except Exception:
        import json
        return False, json.loads(body)


def closed_after(make: Callable[..., T]) -> Iterator[Callable[..., T]]:
    """A fixture body: yields a factory that keeps what ``make`` builds, and closes each after the test."""
    made: list[Any] = []

    def keep(*args: Any, **kwargs: Any) -> T:
        thing = make(*args, **kwargs)
        made.append(thing)
        return thing
    yield keep
    for thing in made:
        thing.close()
