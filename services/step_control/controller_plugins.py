"""The robot-specific part of step control: the StepControllerPlugin interface and the two shipped plugins.

A plugin receives steps one at a time (``execute_step``), must not block on them, and reports each step's
end through the listener the executor attached (``report``), with the foot as it actually landed when the
walking controller knows it. The executor owns timing, timeouts and the state machine, so a plugin only talks to
its walking controller.

A plugin whose controller takes steps ahead (``lookahead`` > 1) and announces when it starts each one
(``announce_start``) can have a step it holds replaced until then: ``execute_step`` with the same index replaces it,
``withdraw`` drops the ones not started (``replaces_until_started`` says whether the controller honours that).
"""
from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any

import zenoh

from common.model import codec
from common.model.messages import Feet, Foot, Step
from common.pluginlib.params import ParameterSet
from common.pluginlib.plugins import Plugin
from common.runtime import guard, keyspace
from services.step_control.landing_noise import LandingNoise, landing_rng

#: ``listener(index, ok, message)``, or ``listener(index, ok, message, foot)`` when the controller reported where
#: the foot actually landed.
StepListener = Callable[..., None]
StartListener = Callable[[int], None]


class StepControllerPlugin(Plugin):
    """Hands steps to a walking controller and reports when each is done (one active at a time)."""

    singleton = True

    def __init__(self, name: str, params: dict[str, Any] | None = None):
        super().__init__(name, params)
        self._listener: StepListener | None = None
        self._on_start: StartListener | None = None
        self._feet: Feet | None = None
        self._feet_lock = threading.Lock()
        self.session: Any = None
        self.ns = "footstep"

    def attach(self, listener: StepListener, session: Any = None, ns: str = "footstep",
               on_start: StartListener | None = None) -> None:
        """Connect the plugin to the executor (and, for plugins that need one, to the service's Zenoh session)."""
        self._listener = listener
        self._on_start = on_start
        self.session = session
        self.ns = ns

    @property
    def replaces_until_started(self) -> bool:
        """Whether a step handed over can still be replaced (or withdrawn) until the controller announces its start."""
        return False

    def withdraw(self, after: int) -> None:
        """Drop the steps handed over with an index above ``after`` that have not started (only asked of a plugin
        that ``replaces_until_started``)."""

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

    def announce_start(self, step: Step | int) -> None:
        """Tell the executor that the controller started ``step`` (its swing began): it can no longer be replaced."""
        if self._on_start is not None:
            self._on_start(step.index if isinstance(step, Step) else int(step))

    def report(self, step: Step | int, ok: bool = True, message: str = "", foot: Foot | None = None) -> None:
        """Tell the executor that a step ended; a successful step moves the robot's foot to where it landed
        (``foot``, as the controller measured it; the planned pose when it gives none)."""
        index = step.index if isinstance(step, Step) else int(step)
        landed = foot or (step.foot if isinstance(step, Step) else None)
        if ok and landed is not None:
            with self._feet_lock:
                if self._feet is not None:
                    self._feet = Feet(landed.copy() if landed.leg == "left" else self._feet.left,
                                      landed.copy() if landed.leg == "right" else self._feet.right)
        if self._listener is not None:
            if foot is not None:
                self._listener(index, ok, message, foot.copy())
            else:
                self._listener(index, ok, message)


class SimulatedWalkingController(StepControllerPlugin):
    """Walks in simulation: each step takes step_duration x speed_factor, its transfer (double support:
    ``transfer_duration``, or the plugin's ``transfer_share`` of a step that has none, 0.25) and then its swing
    (``swing_duration``), both scaled alike; the foot lands with the landing error of ``simulation/landing/*``
    (``landing_noise``). The plan's transfer follows a touchdown; the simulation spends it before the swing instead
    (the weight moving onto the stance foot), which keeps a step replaceable until then and the walk as long.
    A step handed over is replaced by a newer one of the same index until its swing starts. Faults can be
    injected for tests.

    Parameters (plugin params, overridden by ``simulation/*`` of the parameter set): ``speed_factor`` (1.0),
    ``fail_at_step`` (-1: never), ``hang_at_step`` (-1: never; that step is never reported done); and of the set
    only: ``simulation/landing/*`` and ``simulation/seed`` (0).
    """

    def __init__(self, name: str, params: dict[str, Any] | None = None):
        super().__init__(name, params)
        self.speed_factor = float(self.param("speed_factor", 1.0))
        self.transfer_share = float(self.param("transfer_share", 0.25))
        if not 0.0 <= self.transfer_share < 1.0:
            raise ValueError(f"transfer_share must be within [0, 1), got {self.transfer_share}")
        self.fail_at: set[int] = set()
        self.hang_at: set[int] = set()
        self.executed: list[int] = []
        self.landed: list[Foot] = []
        self.noise = LandingNoise()
        self._rng = landing_rng(0)
        self._pending: dict[int, Step] = {}
        self._started = -1  # the highest index whose swing began: a later message for it or below is too late
        self._cv = threading.Condition()
        self._closed = False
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
        self.noise = LandingNoise.from_params(global_params)
        self._rng = landing_rng(global_params.get_int("simulation/seed", 0))

    @property
    def replaces_until_started(self) -> bool:
        return True

    def inject_fault(self, kind: str, index: int) -> None:
        """Make step ``index`` fail (``kind='fail'``) or never finish (``kind='hang'``)."""
        {"fail": self.fail_at, "hang": self.hang_at}[kind].add(int(index))

    def start_walk(self, feet: Feet) -> None:
        super().start_walk(feet)
        self._halt.clear()
        with self._cv:
            self._started = -1

    def execute_step(self, step: Step) -> None:
        with self._cv:
            if step.index <= self._started:
                return  # its swing began already: a newer version cannot replace it, and it is not walked twice
            if len(self._pending) >= 1000 and step.index not in self._pending:
                raise RuntimeError("the simulated controller holds 1000 steps already")
            self._pending[step.index] = step.copy()
            self._cv.notify_all()

    def withdraw(self, after: int) -> None:
        with self._cv:
            for i in [i for i in self._pending if i > after]:
                del self._pending[i]

    def expected_duration(self, step: Step) -> float:
        return float(step.step_duration) * self.speed_factor

    def phases(self, step: Step) -> tuple[float, float]:
        """Seconds of (transfer, swing) the simulation spends on ``step``: its own split of the step duration."""
        total = self.expected_duration(step)
        swing, transfer = float(step.swing_duration or 0.0), float(step.transfer_duration or 0.0)
        share = transfer / (swing + transfer) if transfer > 0.0 and swing + transfer > 0.0 else self.transfer_share
        return share * total, (1.0 - share) * total

    def stop(self, emergency: bool) -> None:
        if emergency:
            self._halt.set()
            with self._cv:
                self._pending.clear()

    def close(self) -> None:
        self._halt.set()
        with self._cv:
            self._closed = True
            self._cv.notify_all()

    def land(self, step: Step) -> Foot:
        """Where the foot of ``step`` lands (the landing error drawn from the seeded generator)."""
        return self.noise.land(step.foot, self._rng)

    def _next(self) -> Step | None:
        with self._cv:
            while not self._pending and not self._closed:
                self._cv.wait()
            return None if self._closed else self._pending[min(self._pending)]

    def _run(self) -> None:
        while True:
            step = self._next()
            if step is None:
                return
            transfer, _ = self.phases(step)
            halted = self._halt.wait(transfer)
            with self._cv:
                step = self._pending.pop(step.index, None)  # the newest version handed over, unless withdrawn
                if step is not None and not halted:
                    self._started = max(self._started, step.index)
            if step is None or halted:
                continue
            self.announce_start(step)
            if self._halt.wait(self.phases(step)[1]):
                continue
            if step.index in self.hang_at:
                continue
            if step.index in self.fail_at:
                self.report(step, False, f"simulated fault at step {step.index}")
                continue
            landed = self.land(step)
            self.executed.append(step.index)
            self.landed.append(landed)
            self.report(step, True, "", landed)


class ZenohBridgeController(StepControllerPlugin):
    """Forwards each step to an external walking controller over Zenoh and waits for its done message.

    Keys (under the namespace): ``step_control/bridge/step`` (put ``{index, step}``), ``.../done`` (the
    controller puts ``{index, ok?, message?, foot?}`` when a step ends, ``foot`` being where it actually landed, and
    may put ``{index, started: true}`` when its swing starts), ``.../stop`` (put ``{emergency, after?}``).
    A controller that announces starts promises that a newer step message with an index it has not started
    replaces the one it holds, and that ``stop`` with ``after`` drops the steps above that index it has not
    started (the walk goes on); step control only replaces steps of a controller once it heard a start from it.
    Payloads: msgpack by default, ``encoding: json`` in the params; done messages may be either. A malformed done
    message, or a malformed ``foot`` in one (the step then counts as landed where it was planned), is dropped and
    counted in ``faults``.
    """

    def __init__(self, name: str, params: dict[str, Any] | None = None):
        super().__init__(name, params)
        self.prefix = str(self.param("key_prefix", "step_control/bridge"))
        self.fmt = codec.JSON if str(self.param("encoding", "msgpack")) == "json" else codec.MSGPACK
        self.time_factor = float(self.param("time_factor", 1.0))
        self._sub: Any = None
        self._sent: dict[int, Step] = {}
        self._lock = threading.Lock()
        self._announces_starts = False
        self.faults: dict[str, int] = {}
        self.last_fault = ""

    def initialize(self, global_params: ParameterSet) -> None:
        self.time_factor = float(global_params.get("bridge/time_factor", self.param("time_factor", 1.0)))

    def key(self, suffix: str) -> str:
        return f"{self.ns}/{self.prefix}/{suffix}"

    def attach(self, listener: StepListener, session: Any = None, ns: str = "footstep",
               on_start: StartListener | None = None) -> None:
        super().attach(listener, session, ns, on_start)
        if session is None:
            raise ValueError("the Zenoh bridge controller needs a Zenoh session")
        self.close()
        self._sub = session.declare_subscriber(self.key("done"), self._on_done)

    @property
    def replaces_until_started(self) -> bool:
        return self._announces_starts

    def expected_duration(self, step: Step) -> float:
        return float(step.step_duration) * self.time_factor

    def _put(self, suffix: str, obj: Any) -> None:
        # a step command or a cancel must not be dropped when the link is congested: wait for room instead
        self.session.put(self.key(suffix), codec.encode(obj, self.fmt), encoding=codec.zenoh_encoding(self.fmt),
                         congestion_control=zenoh.CongestionControl.BLOCK)

    def execute_step(self, step: Step) -> None:
        with self._lock:
            self._sent[step.index] = step.copy()
            while len(self._sent) > 64:
                self._sent.pop(min(self._sent))
        self._put("step", {"index": step.index, "step": step.to_dict()})

    def withdraw(self, after: int) -> None:
        with self._lock:
            for i in [i for i in self._sent if i > after]:
                del self._sent[i]
        self._put("stop", {"emergency": False, "after": int(after)})

    def stop(self, emergency: bool) -> None:
        self._put("stop", {"emergency": bool(emergency)})

    def _fault(self, kind: str, detail: str) -> None:
        with self._lock:
            self.faults[kind] = self.faults.get(kind, 0) + 1
            self.last_fault = f"{kind}: {detail}"[:300]

    def _landed(self, msg: dict[str, Any], step: Step) -> Foot | None:
        """The done message's ``foot``, when it is a well-formed foot of the step's leg (None otherwise)."""
        raw = msg.get("foot")
        if raw is None:
            return None
        try:
            foot = Foot.from_dict(raw)
        except (KeyError, TypeError, ValueError, AttributeError) as e:
            self._fault("malformed_foot", f"step {step.index}: {type(e).__name__}: {e}")
            return None
        if foot.leg != step.foot.leg:
            self._fault("malformed_foot", f"step {step.index} moves the {step.foot.leg} foot, the done message "
                                          f"reports the {foot.leg} one")
            return None
        return foot

    def _on_done(self, sample: Any) -> None:
        try:
            msg, _ = guard.decode_payload(sample.payload, str(sample.encoding), key=str(sample.key_expr),
                                          limit=keyspace.max_bytes("step_control/bridge/done"))
            index = int(msg["index"])
            started = msg.get("started", False) is True
            ok = bool(msg.get("ok", True))
            message = str(msg.get("message", ""))[:200]
        except Exception as e:  # a malformed done message from a foreign controller must not kill the subscriber
            self._fault("malformed_done", f"{type(e).__name__}: {e}")
            return
        if started:
            self._announces_starts = True
            with self._lock:
                known = index in self._sent
            if known:
                self.announce_start(index)
            return
        with self._lock:
            step = self._sent.pop(index, None)
        if step is not None:
            self.report(step, ok, message, self._landed(msg, step) if ok else None)

    def close(self) -> None:
        if self._sub is not None:
            try:
                self._sub.undeclare()
            except Exception:
                pass
            self._sub = None
