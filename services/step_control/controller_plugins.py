"""The robot-specific part of step control: the StepControllerPlugin interface and the two shipped plugins.

A plugin receives steps one at a time (``execute_step``), must not block on them, and reports each step's
end through the listener the executor attached (``report``). The executor owns timing, timeouts and the
state machine, so a plugin only talks to its walking controller.
"""
from __future__ import annotations

import queue
import threading
from collections.abc import Callable
from typing import Any

from common.model import codec
from common.model.messages import Feet, Foot, Step
from common.pluginlib.params import ParameterSet
from common.pluginlib.plugins import Plugin
from common.runtime import guard, keyspace

StepListener = Callable[[int, bool, str], None]


class StepControllerPlugin(Plugin):
    """Hands steps to a walking controller and reports when each is done (one active at a time)."""

    singleton = True

    def __init__(self, name: str, params: dict[str, Any] | None = None):
        super().__init__(name, params)
        self._listener: StepListener | None = None
        self._feet: Feet | None = None
        self._feet_lock = threading.Lock()
        self.session: Any = None
        self.ns = "footstep"

    def attach(self, listener: StepListener, session: Any = None, ns: str = "footstep") -> None:
        """Connect the plugin to the executor (and, for plugins that need one, to the service's Zenoh session)."""
        self._listener = listener
        self.session = session
        self.ns = ns

    def start_walk(self, feet: Feet) -> None:
        """A walk begins (or resumes) with the robot standing on ``feet``."""
        with self._feet_lock:
            self._feet = feet.copy()

    def execute_step(self, step: Step) -> None:
        """Take over one step; return at once and call ``report`` when it ends."""
        raise NotImplementedError

    def stop(self, emergency: bool) -> None:
        """No more steps follow; ``emergency`` means halt now, without finishing the current step."""

    def expected_duration(self, step: Step) -> float:
        """How long this controller should take for ``step`` (the executor's timeout scales it)."""
        return float(step.step_duration)

    def feet(self) -> Feet | None:
        """The robot's current feet as this controller knows them."""
        with self._feet_lock:
            return self._feet.copy() if self._feet is not None else None

    def close(self) -> None:
        """Release threads and Zenoh entities (the plugin is being replaced or the service stops)."""

    def report(self, step: Step | int, ok: bool = True, message: str = "", foot: Foot | None = None) -> None:
        """Tell the executor that a step ended; a successful step moves the robot's foot onto it."""
        index = step.index if isinstance(step, Step) else int(step)
        landed = foot or (step.foot if isinstance(step, Step) else None)
        if ok and landed is not None:
            with self._feet_lock:
                if self._feet is not None:
                    self._feet = Feet(landed.copy() if landed.leg == "left" else self._feet.left,
                                      landed.copy() if landed.leg == "right" else self._feet.right)
        if self._listener is not None:
            self._listener(index, ok, message)


class SimulatedWalkingController(StepControllerPlugin):
    """Walks in simulation: each step takes step_duration x speed_factor; faults can be injected for tests.

    Parameters (plugin params, overridden by ``simulation/*`` of the parameter set): ``speed_factor`` (1.0),
    ``fail_at_step`` (-1: never), ``hang_at_step`` (-1: never; that step is never reported done).
    """

    def __init__(self, name: str, params: dict[str, Any] | None = None):
        super().__init__(name, params)
        self.speed_factor = float(self.param("speed_factor", 1.0))
        self.fail_at: set[int] = set()
        self.hang_at: set[int] = set()
        self.executed: list[int] = []
        self._steps: queue.Queue[Step | None] = queue.Queue(maxsize=1000)
        self._halt = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"sim-walk-{name}", daemon=True)
        self._thread.start()

    def initialize(self, global_params: ParameterSet) -> None:
        self.speed_factor = float(global_params.get("simulation/speed_factor", self.param("speed_factor", 1.0)))
        if self.speed_factor < 0:
            raise ValueError(f"simulation/speed_factor must be >= 0, got {self.speed_factor}")
        for attr, key in (("fail_at", "fail_at_step"), ("hang_at", "hang_at_step")):
            v = int(global_params.get(f"simulation/{key}", self.param(key, -1)))
            setattr(self, attr, {v} if v >= 0 else set())

    def inject_fault(self, kind: str, index: int) -> None:
        """Make step ``index`` fail (``kind='fail'``) or never finish (``kind='hang'``)."""
        {"fail": self.fail_at, "hang": self.hang_at}[kind].add(int(index))

    def start_walk(self, feet: Feet) -> None:
        super().start_walk(feet)
        self._halt.clear()

    def execute_step(self, step: Step) -> None:
        self._steps.put_nowait(step.copy())

    def expected_duration(self, step: Step) -> float:
        return float(step.step_duration) * self.speed_factor

    def stop(self, emergency: bool) -> None:
        if emergency:
            self._halt.set()
            while not self._steps.empty():
                try:
                    self._steps.get_nowait()
                except queue.Empty:
                    break

    def close(self) -> None:
        self._halt.set()
        self._steps.put(None)

    def _run(self) -> None:
        while True:
            step = self._steps.get()
            if step is None:
                return
            if self._halt.wait(self.expected_duration(step)):
                continue
            if step.index in self.hang_at:
                continue
            if step.index in self.fail_at:
                self.report(step, False, f"simulated fault at step {step.index}")
                continue
            self.executed.append(step.index)
            self.report(step)


class ZenohBridgeController(StepControllerPlugin):
    """Forwards each step to an external walking controller over Zenoh and waits for its done message.

    Keys (under the namespace): ``step_control/bridge/step`` (put ``{index, step}``), ``.../done`` (the
    controller puts ``{index, ok?, message?}``), ``.../stop`` (put ``{emergency}``). Payloads: msgpack by
    default, ``encoding: json`` in the params; done messages may be either.
    """

    def __init__(self, name: str, params: dict[str, Any] | None = None):
        super().__init__(name, params)
        self.prefix = str(self.param("key_prefix", "step_control/bridge"))
        self.fmt = codec.JSON if str(self.param("encoding", "msgpack")) == "json" else codec.MSGPACK
        self.time_factor = float(self.param("time_factor", 1.0))
        self._sub: Any = None
        self._sent: dict[int, Step] = {}
        self._lock = threading.Lock()

    def initialize(self, global_params: ParameterSet) -> None:
        self.time_factor = float(global_params.get("bridge/time_factor", self.param("time_factor", 1.0)))

    def key(self, suffix: str) -> str:
        return f"{self.ns}/{self.prefix}/{suffix}"

    def attach(self, listener: StepListener, session: Any = None, ns: str = "footstep") -> None:
        super().attach(listener, session, ns)
        if session is None:
            raise ValueError("the Zenoh bridge controller needs a Zenoh session")
        self.close()
        self._sub = session.declare_subscriber(self.key("done"), self._on_done)

    def expected_duration(self, step: Step) -> float:
        return float(step.step_duration) * self.time_factor

    def _put(self, suffix: str, obj: Any) -> None:
        self.session.put(self.key(suffix), codec.encode(obj, self.fmt), encoding=codec.zenoh_encoding(self.fmt))

    def execute_step(self, step: Step) -> None:
        with self._lock:
            self._sent[step.index] = step.copy()
            while len(self._sent) > 64:
                self._sent.pop(min(self._sent))
        self._put("step", {"index": step.index, "step": step.to_dict()})

    def stop(self, emergency: bool) -> None:
        self._put("stop", {"emergency": bool(emergency)})

    def _on_done(self, sample: Any) -> None:
        try:
            msg, _ = guard.decode_payload(sample.payload, str(sample.encoding), key=str(sample.key_expr),
                                          limit=keyspace.max_bytes("step_control/bridge/done"))
            index = int(msg["index"])
            ok = bool(msg.get("ok", True))
            message = str(msg.get("message", ""))
        except Exception:  # a malformed done message from a foreign controller must not kill the subscriber
            return
        with self._lock:
            step = self._sent.pop(index, None)
        if step is not None:
            self.report(step, ok, message)

    def close(self) -> None:
        if self._sub is not None:
            try:
                self._sub.undeclare()
            except Exception:
                pass
            self._sub = None
