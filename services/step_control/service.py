"""The step_control service: a thin Zenoh shell around the StepExecutor.

Keys: ``{ns}/step_control/execute``, ``.../command``, ``.../emergency_stop`` and ``.../status`` (queryables;
the last two are keys of their own so access control can grant them alone), ``{ns}/step_control/feedback``
and ``{ns}/robot/feet`` (publishers); it follows ``{ns}/terrain/update`` (only the map's id and version) and asks
``{ns}/planner/status`` and ``.../update_plan`` to check the queued steps against each new map version. The ``step_control`` param-set role swaps the controller plugin and the
executor settings between walks (a walk in progress finishes with what it started with).
"""
from __future__ import annotations

import argparse
import logging
import shutil
import threading
import time
from pathlib import Path
from typing import Any

import yaml

from common.model.errors import ErrorCode, ServiceError
from common.model.messages import StepPlan
from common.pluginlib import config
from common.pluginlib.params import ParameterSet
from common.pluginlib.plugins import PluginDatabase, PluginError, PluginManager
from common.runtime.service import Service
from common.runtime.state import service_dir, state_root
from common.runtime.zenoh_session import add_session_args
from common.walking.reachability_sets import ReachabilitySets, params_fetcher
from common.walking.walk_report import PROGRESS_FIELDS, clean_waypoints
from services.step_control.controller_plugins import (
    SimulatedWalkingController,
    StepControllerPlugin,
    ZenohBridgeController,
)
from services.step_control.executor_params import ExecutorParams
from services.step_control.journal import Journal
from services.step_control.map_checks import planner_check
from services.step_control.rerun_view import StepControlView
from services.step_control.state_machine import StepExecutor

log = logging.getLogger("footstep.step_control")
ROLE = "step_control"
TICK_HANG_LIMIT = 10.0  # a feet/feedback tick (milliseconds of work) that holds the ticker this long hangs


def default_journal_path(namespace: str) -> Path:
    """``STATE/{namespace}/step_control/walk.journal``; a journal of the layout before namespaces
    (``{state}/step_control/{namespace}.journal``, state then defaulting to ``~/.local/state/footstep``) is named
    for its namespace, so it is moved there."""
    path = service_dir("step_control", namespace) / "walk.journal"
    if not path.exists():
        legacy = namespace.strip("/").replace("/", "_") + ".journal"
        for root in (state_root(), Path.home() / ".local" / "state" / "footstep"):
            old = root / "step_control" / legacy
            if old.is_file():
                path.parent.mkdir(parents=True, exist_ok=True)
                shutil.move(str(old), str(path))
                log.warning("step_control: moved the walk journal %s to %s (state is kept per namespace now)",
                            old, path)
                break
    return path


class StepControlService:
    """Owns the executor, the plugin manager and the Zenoh entities of the step controller."""

    def __init__(self, svc: Service, params: ParameterSet, journal_path: Path):
        self.svc = svc
        self.db = PluginDatabase()
        self.db.register_all([SimulatedWalkingController, ZenohBridgeController])
        self.db.discover()
        self.plugins = PluginManager(self.db)
        self.view = StepControlView(svc.rr)
        self._pending: ParameterSet | None = None
        self._lock = threading.Lock()
        self.feet_rate = 10.0
        self.reach = ReachabilitySets(params_fetcher(svc.get), config.parameter_sets)
        self.executor = StepExecutor(ExecutorParams.from_params(params), journal=Journal(journal_path),
                                     listener=self._on_event, reachability=self.reach.model_for,
                                     plan_check=planner_check(svc.get, lambda: self.executor.walk.params.map_check_timeout))
        svc.queryable("step_control/emergency_stop", lambda req, q: self.executor.emergency_stop())
        svc.queryable("step_control/status", lambda req, q: self._command({"command": "status"}, q))
        self.apply_param_set(params)
        svc.running_set(ROLE, params)
        # concurrent: checking a plan made with another parameter set than the planner's may ask params for it
        svc.queryable("step_control/execute", self._execute, schema="step_control_execute", concurrent=True)
        svc.queryable("step_control/command", self._command, schema="step_control_command")
        svc.on_param_set(ROLE, self._on_param_set)
        svc.on_param_set("planner", self._on_planner_set, report=False)
        svc.subscribe("step_control/navigation", self._on_navigation)
        svc.subscribe("terrain/update", self._on_terrain)
        self._ticker = svc.worker("step-control-tick", self._tick, restart=True)
        walker = getattr(self.executor, "_thread", None)
        if walker is not None:
            svc.supervisor.watch("step-executor", walker)

    # ------------------------------------------------------------ parameters and plugins

    def apply_param_set(self, ps: ParameterSet) -> None:
        """Load the set's plugin set and settings now (the executor must not be walking)."""
        exec_params = ExecutorParams.from_params(ps)
        rate = ps.get_float("step_control/feet_rate", 10.0)
        if not 0.1 <= rate <= 1000:
            raise ValueError("step_control/feet_rate must be within [0.1, 1000] Hz")
        self.plugins.load_set(config.plugin_set(ps.plugin_set, self.db), ps.plugin_set, ps)
        plugin = self.plugins.get_plugin(StepControllerPlugin)
        if plugin is None:
            raise PluginError(f"plugin set {ps.plugin_set!r} has no StepControllerPlugin")
        self.executor.set_controller(plugin, self.svc.session, self.svc.ns)
        self.executor.set_params(exec_params)
        self.feet_rate = rate
        self.view.text(f"parameter set {ps.name!r} (revision {ps.revision}): controller {plugin.name}")
        log.info("step_control: parameter set %s, controller %s", ps.name, plugin.name)

    def _on_planner_set(self, ps: ParameterSet) -> None:
        """The planner's set: the robot drawn, and the reachability that plans naming no set are checked with."""
        self.view.set_robot(ps)
        try:
            self.reach.follow(ps)
        except (ValueError, TypeError) as e:
            log.warning("step_control: planner set %s has no usable reachability model: %s", ps.name, e)

    def _on_param_set(self, ps: ParameterSet) -> None:
        with self._lock:
            self._pending = ps
            walking = self.executor.is_walking()
        if walking:
            self.svc.report_applied(ROLE, ps, False, "a walk is running; the set is loaded when it ends",
                                    pending=True)
        self._apply_pending()

    def _apply_pending(self) -> None:
        with self._lock:
            ps = self._pending
            if ps is None or self.executor.is_walking():
                return
            self._pending = None
        try:
            self.apply_param_set(ps)
        except Exception as e:  # whatever the set does wrong, the service keeps the one it runs and says why
            self.svc.report_applied(ROLE, ps, False, f"{type(e).__name__}: {e}")
            self.view.text(f"refused parameter set {ps.name!r}: {e}", level="WARN")
            return
        self.svc.report_applied(ROLE, ps, True)

    # ------------------------------------------------------------ queryables

    def _execute(self, req: dict[str, Any], _query: Any) -> dict[str, Any]:
        plan = StepPlan.from_dict(req["plan"])
        reply = self.executor.execute(plan, str(req.get("mode", "auto")))
        reply["feedback"] = self.executor.feedback().to_dict()
        return reply

    def _command(self, req: dict[str, Any], _query: Any) -> dict[str, Any]:
        cmd = req["command"]
        ex = self.executor
        actions = {"pause": ex.pause, "resume": ex.resume, "stop": ex.stop, "emergency_stop": ex.emergency_stop,
                   "status": lambda: {"accepted": True, "state": ex.state.value, "feedback": ex.feedback().to_dict(),
                                      "controller": self._controller_status(), "health": self.svc.health()}}
        if cmd not in actions:
            raise ServiceError(ErrorCode.INVALID_REQUEST, f"unknown command {cmd!r}", "/command")
        return actions[cmd]()

    def _controller_status(self) -> dict[str, Any]:
        """The controller plugin, whether it reports where feet land, and the bad messages it dropped."""
        plugin = self.executor.controller
        fb = self.executor.feedback()
        return {"name": plugin.name if plugin is not None else "", "landed_poses": fb.landed_poses,
                "faults": dict(getattr(plugin, "faults", {})), "last_fault": str(getattr(plugin, "last_fault", ""))}

    def _on_terrain(self, obj: Any) -> None:
        """A terrain update or heartbeat: only its map id and version are read (the queued steps' checks use it)."""
        if isinstance(obj, dict) and isinstance(obj.get("version"), int):
            self.executor.note_terrain(str(obj.get("map_id", "")), int(obj["version"]))

    def _on_navigation(self, obj: Any) -> None:
        """Progress of the client navigating the robot: kept (known fields, plain values) and repeated in feedback."""
        if not isinstance(obj, dict):
            return
        keep = {k: v for k, v in obj.items() if k in PROGRESS_FIELDS and (v is None or isinstance(
            v, (str, int, float, bool)) or (isinstance(v, list) and len(v) <= 3 and
                                            all(isinstance(x, (int, float)) for x in v)))}
        if isinstance(keep.get("message"), str):
            keep["message"] = keep["message"][:300]
        if obj.get("waypoints") is not None:
            keep["waypoints"] = clean_waypoints(obj["waypoints"])
        self.executor.set_navigation(keep)

    # ------------------------------------------------------------ publishing

    def _on_event(self, kind: str, data: dict[str, Any]) -> None:
        if kind == "feedback":
            self.svc.publish("step_control/feedback", data["feedback"].to_dict(), json_twin=True)
            self.view.feedback(data["feedback"])
        elif kind == "performed":
            self.svc.publish("robot/feet", data["feet"].to_dict(), json_twin=True)
            self.view.performed(data["step"], data["feet"])
        elif kind == "sent":
            self.view.executing(data["step"])
        elif kind in ("walk", "update"):
            self.view.queued(data["steps"])
        elif kind == "state":
            self.view.text(f"state {data['state']}: {data['message']}",
                           level="ERROR" if data["state"] == "FAILED" else "INFO")

    def _tick(self) -> None:
        last_fb = 0.0
        while not self.svc.wait(1.0 / self.feet_rate):
            try:
                with self.svc.busy("step-control-tick", TICK_HANG_LIMIT, "a feet and feedback tick"):
                    self._apply_pending()
                    self.svc.publish("robot/feet", self.executor.feet().to_dict(), json_twin=True)
                    now = time.monotonic()
                    if now - last_fb >= 1.0:
                        self.svc.publish("step_control/feedback", self.executor.feedback().to_dict(), json_twin=True)
                        last_fb = now
            except Exception as e:  # a publishing hiccup must not end the periodic publishing
                self.svc.faults.record("step_control/tick", e)

    def close(self) -> None:
        self.executor.close()


def parse_overrides(items: list[str]) -> dict[str, Any]:
    """``key/path=value`` flags (values parsed as YAML) as a nested dict."""
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip("/"):
            raise ValueError(f"--param needs KEY=VALUE, got {item!r}")
        node = out
        parts = [p for p in key.strip("/").split("/") if p]
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = yaml.safe_load(raw)
    return out


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="footstep service step_control",
                                description="Feed planned steps to the robot's walking controller and report progress.")
    add_session_args(p)
    p.add_argument("--param-set", default="step_control", help="parameter set to start with (default: %(default)s)")
    p.add_argument("--param", action="append", default=[], metavar="KEY=VALUE",
                   help="override a parameter of the start set, e.g. simulation/speed_factor=0.05 (repeatable)")
    p.add_argument("--journal", default=None, metavar="FILE",
                   help="journal file (default: STATE/NAMESPACE/step_control/walk.journal, STATE being "
                        "$FOOTSTEP_STATE_DIR or ./var)")
    return p


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    args = build_parser().parse_args(argv)
    sets = config.parameter_sets()
    if args.param_set not in sets:
        raise SystemExit(f"unknown parameter set {args.param_set!r} (known: {', '.join(sorted(sets))})")
    params = sets[args.param_set].merged(parse_overrides(args.param))
    svc = Service("step_control", args)
    journal = Path(args.journal) if args.journal else default_journal_path(svc.ns)
    try:
        sc = StepControlService(svc, params, journal)
    except Exception:
        svc.close()
        raise
    log.info("step_control up in namespace %s, journal %s, state %s", svc.ns, journal, sc.executor.state.value)
    try:
        svc.run()
    finally:
        sc.close()
    return 0
