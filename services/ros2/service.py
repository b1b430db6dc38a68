"""The ros2 service: the gateway's thin Zenoh shell. It joins the ROS 2 graph as a node (rmw_zenoh's wire format)
and translates; the planner, step_control and terrain do the work, reached over Zenoh like any client does.

ROS side: PointCloud2 in (``/points``) goes to ``{ns}/terrain/points``; a PoseStamped on ``/goal_pose`` is planned
(and walked, with ``goal_action: walk``); every plan goes out as a nav_msgs/Path and a latched MarkerArray; the
walk's progress as a std_msgs/String of JSON; every body path (``planner/body_path/result``) as a latched
nav_msgs/Path of its own; the PlanFootsteps action plans (and walks) on request, Nav2's NavigateToPose walks.
Project side:
``{ns}/ros2/status`` answers the counters (clouds forwarded, samples dropped and why, goal latencies).
"""
from __future__ import annotations

import argparse
import logging
import threading
import time
from collections import Counter
from typing import Any

import numpy as np

from common.model.errors import ServiceError
from common.model.messages import Feet, Pose, StepPlanRequest
from common.runtime import keyspace
from common.runtime.client import FootstepClient
from common.runtime.service import Service
from common.runtime.zenoh_session import options_from_args
from services.ros2 import types, wire
from services.ros2.action import ActionServer
from services.ros2.frames import FrameMapper, Unresolved, transform_points
from services.ros2.gateway import GatewayConfig, Refused, Translator
from services.ros2.goal_limits import GoalGate
from services.ros2.navigate_action import NavigateToPoseGoals
from services.ros2.node import RosNode
from services.ros2.plan_action import PlanFootstepsGoals
from services.ros2.tf_buffer import TransformBuffer
from services.ros2.tf_listener import TfListener
from services.ros2.tf_out import SoleFrames
from services.ros2.walking import FIRST_PLAN_TIMEOUT, GoalWalker

log = logging.getLogger("footstep.ros2")
#: A PointCloud2 may carry up to the terrain's point limit at up to 48 bytes a point (x, y, z, rgb, normals, ...).
CLOUD_LIMIT = keyspace.DEFAULT_MAX_POINTS * 48 + keyspace.POINTS_OVERHEAD
GOAL_LIMIT = 64 * 1024


def navigate(client: FootstepClient, walker: GoalWalker, request: StepPlanRequest, walk: bool,
             on_plan: Any = None, on_feedback: Any = None) -> tuple[dict[str, Any], int]:
    """Plan to ``request``'s goal, or with ``walk`` start walking there: (planner result, walk id or -1), once a
    plan exists (for a walk: once step control took the first one; the walk goes on, a newer goal stops it).

    Walking goes through the live loop's navigation library (``walker``): it plans to the farthest stance on mapped
    ground and stitches replans in as the map grows, so a goal the sensor has not seen yet is walked to, not
    refused. ``on_plan(result)`` runs for every plan (for a walk: each one step control took). The request's
    ``waypoints`` are walked through on the way. Raises ServiceError.
    """
    if walk:
        goal = request.goal if isinstance(request.goal, Pose) else request.goal.center()
        w = walker.start(goal, request.waypoints, on_plan)
        if w.wait_first(FIRST_PLAN_TIMEOUT):
            return w.first_result, w.walk_id
        out = w.outcome
        why = out.message if out is not None else f"no plan reached step control in {FIRST_PLAN_TIMEOUT:.0f} s"
        return {"ok": False, "status": out.code if out is not None else "NO_SOLUTION", "message": why}, -1
    result = client.plan(request, on_feedback=on_feedback)
    if on_plan is not None and result.get("ok", True) and (result.get("plan") or {}).get("steps"):
        on_plan(result)
    return result, -1


class LatestSlot:
    """Hands the newest item to one worker; an item not yet taken is replaced (and counted) by a newer one."""

    def __init__(self) -> None:
        self._cv = threading.Condition()
        self._item: Any = None
        self.replaced = 0

    def put(self, item: Any) -> None:
        with self._cv:
            if self._item is not None:
                self.replaced += 1
            self._item = item
            self._cv.notify()

    def take(self, timeout: float) -> Any:
        with self._cv:
            if self._item is None:
                self._cv.wait(timeout)
            item, self._item = self._item, None
            return item


class Ros2Gateway:
    """The node, its endpoints and the workers that move messages between ROS 2 and the services."""

    def __init__(self, svc: Service, cfg: GatewayConfig):
        self.svc, self.cfg = svc, cfg
        self.tr = Translator(cfg)
        self.tr.warm_up()
        self.client = FootstepClient(svc.session, svc.ns)
        self.walker = GoalWalker(self.client, lambda r: self.publish_plan(r["plan"]))
        self.node = RosNode(svc.session, domain=cfg.domain, namespace=cfg.namespace, name=cfg.node,
                            enclave=cfg.enclave, distro=cfg.distro)
        self._feet: Feet | None = None
        self._feet_centre: np.ndarray | None = None
        self.tf_cfg = cfg.tf
        self.tf = TransformBuffer(self.tf_cfg.cache_s)
        self.frames = FrameMapper(self.tf, cfg.world_frame, self.tf_cfg, cfg.sensor_height)
        self.tf_in = TfListener(self.node, self.tr, self.tf, self.tf_cfg) if self.tf_cfg.enabled else None
        if self.tf_in is not None:
            self.tr.frames = self.frames
        self.soles = SoleFrames(self.node, self.tr, self.tf_cfg, cfg.world_frame, self.tf) \
            if self.tf_cfg.publish else None
        self.gate = GoalGate(svc)
        self.cloud_refusals: Counter[str] = Counter()
        self._clouds, self._goals = LatestSlot(), LatestSlot()
        self._running_goal: str | None = None
        self.stats: dict[str, Any] = {"clouds": 0, "goals": 0, "plans_published": 0, "body_paths_published": 0,
                                      "last_goal": None, "clouds_via_tf": 0, "clouds_origin_guessed": 0,
                                      "last_cloud_refusal": None}
        self.path_pub = self.node.publisher(cfg.path_topic, types.PATH, wire.QoS(depth=10))
        self.body_path_pub = self.node.publisher(cfg.body_path_topic, types.PATH, wire.QOS_LATCHED)
        self.markers_pub = self.node.publisher(cfg.markers_topic, types.MARKERS, wire.QOS_LATCHED)
        self.state_pub = self.node.publisher(cfg.walk_state_topic, types.STRING, wire.QoS(depth=10))
        self.node.subscription(cfg.points_topic, types.POINTS, self._on_cloud, max_bytes=CLOUD_LIMIT,
                               qos=wire.QOS_SENSOR)
        self.node.subscription(cfg.goal_topic, types.POSE, self._on_goal, max_bytes=GOAL_LIMIT)
        self.action = ActionServer(self.node, self.tr, cfg.action, types.ACTION,
                                   PlanFootstepsGoals(self.tr, self.client, self.walker, self.publish_plan_result,
                                                      self.check_goal))
        self.navigate = ActionServer(self.node, self.tr, cfg.navigate_action, types.NAVIGATE,
                                     NavigateToPoseGoals(self.tr, self.walker,
                                                         lambda msg: self.tr.goal_to_request(msg).goal,
                                                         self.check_goal))
        svc.subscribe("robot/feet", self._on_feet)
        svc.subscribe("step_control/feedback", self._on_walk_feedback)
        svc.subscribe("planner/body_path/result", self._on_body_path)
        svc.queryable("ros2/status", lambda _req, _q: self.status())
        svc.worker("ros2-clouds", self._cloud_loop, restart=True)
        svc.worker("ros2-goals", self._goal_loop, restart=True)
        if self.soles is not None:
            svc.worker("ros2-tf-out", lambda: self.soles.run(lambda: self.svc.stopping), restart=True)
        log.info("ros2: node %s in namespace %s, domain %d (%s); clouds %s, goals %s (%s), actions %s and %s",
                 cfg.node, cfg.namespace, cfg.domain, cfg.distro, self.node.qualified(cfg.points_topic),
                 self.node.qualified(cfg.goal_topic), cfg.goal_action, self.node.qualified(cfg.action),
                 self.node.qualified(cfg.navigate_action))

    # ------------------------------------------------------------ ROS in

    def _on_cloud(self, data: bytes, att: wire.Attachment) -> None:
        self._clouds.put((time.monotonic(), data))

    def _on_goal(self, data: bytes, att: wire.Attachment) -> None:
        self._goals.put((time.monotonic(), data))
        running = self._running_goal
        if running is not None:  # a newer goal preempts the one being planned (not from Zenoh's own thread)
            if self.cfg.goal_action == "walk":
                self.walker.interrupt_planning()
            else:
                threading.Thread(target=self._cancel_plan, args=(running,), name="ros2-preempt", daemon=True).start()

    def check_goal(self, request: StepPlanRequest) -> str | None:
        """Why an action's goal is refused before any plan (goal_limits: non-finite, far off, off the map, beyond
        the navigation's reach), from the robot's feet unless the request names its start; None when it may go."""
        return self.gate.check(request, None if request.start is not None else self._feet)

    def _cancel_plan(self, request_id: str) -> None:
        try:
            self.client.request("planner/cancel", {"id": request_id}, timeout=1.0)
        except ServiceError as e:
            log.info("ros2: could not cancel plan request %s: %s", request_id, e.message)

    def _cloud_loop(self) -> None:
        while not self.svc.stopping:
            item = self._clouds.take(0.5)
            if item is None:
                continue
            _t, data = item
            try:
                points = self.cloud_points(self.tr.decode(data, types.POINTS))
            except Refused as e:
                self.node.count("clouds refused", str(e))
                if isinstance(e, Unresolved):
                    self.cloud_refusals[e.kind] += 1
                    self.stats["last_cloud_refusal"] = str(e)
                continue
            self.svc.publish("terrain/points", points)
            self.stats["clouds"] += 1

    def cloud_points(self, msg: Any) -> dict[str, Any]:
        """The terrain/points message of a PointCloud2: through TF into the world frame at its stamp, with its true
        sensor origin (``frames``); without TF in, a world-frame cloud with the guessed origin."""
        seq = self.stats["clouds"]
        if self.tf_in is None:
            return self.tr.cloud_to_points(msg, self._origin(), seq=seq)
        stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        place = self.frames.place_cloud(msg.header.frame_id, stamp, self._feet_centre)
        t = place.transform
        points = self.tr.cloud_to_points(msg, place.origin, seq=seq,
                                         to_world=None if t is None else (lambda p: transform_points(p, t)))
        self.stats["clouds_via_tf" if place.origin_from == "tf" else "clouds_origin_guessed"] += 1
        return points

    def _origin(self) -> np.ndarray:
        centre = self._feet_centre if self._feet_centre is not None else np.zeros(3)
        return centre + np.array([0.0, 0.0, self.cfg.sensor_height])

    def _goal_loop(self) -> None:
        while not self.svc.stopping:
            item = self._goals.take(0.5)
            if item is not None:
                self.stats["last_goal"] = self.handle_goal(*item)

    def handle_goal(self, t_sample: float, data: bytes) -> dict[str, Any] | None:
        """Plan (and walk) to one PoseStamped; its timing: plan_s after the sample, path_after_plan_s after that."""
        try:
            request = self.tr.goal_to_request(self.tr.decode(data, types.POSE))
        except Refused as e:
            self.node.count("goals refused", str(e))
            self.gate.refused(str(e), "frame" if isinstance(e, Unresolved) else "malformed")
            return self.stats["last_goal"]
        why = self.gate.check(request, self._feet)
        if why is not None:
            self.node.count("goals refused", why)
            return {"id": request.id, "action": self.cfg.goal_action, "ok": False, "error": f"INVALID_GOAL: {why}"}
        self.stats["goals"] += 1
        self._running_goal = request.id
        timing: dict[str, Any] = {"id": request.id, "action": self.cfg.goal_action}

        def on_plan(result: dict[str, Any]) -> None:
            timing["plan_s"] = time.monotonic() - t_sample
            self.publish_plan(result["plan"])
            timing["path_after_plan_s"] = time.monotonic() - t_sample - timing["plan_s"]

        try:
            result, walk_id = navigate(self.client, self.walker, request, self.cfg.goal_action == "walk",
                                       on_plan)
            timing.update(ok="plan_s" in timing, walk_id=walk_id,
                          planning_time=(result.get("stats") or {}).get("planning_time"))
            if "plan_s" not in timing:
                err = result.get("error") or {}
                timing["error"] = f"{result.get('status') or err.get('code')}: " \
                                  f"{result.get('message') or err.get('message', '')}"
        except ServiceError as e:
            timing.update(ok=False, error=f"{e.code.value}: {e.message}")
        finally:
            self._running_goal = None
        if timing.get("ok"):
            log.info("ros2: goal %s planned %.0f ms after its sample, path out %.1f ms later%s", request.id,
                     timing["plan_s"] * 1e3, timing["path_after_plan_s"] * 1e3,
                     f", walk {timing['walk_id']}" if timing.get("walk_id", -1) >= 0 else "")
        else:
            log.warning("ros2: goal %s failed: %s", request.id, timing.get("error"))
        return timing

    # ------------------------------------------------------------ project in, ROS out

    def publish_plan(self, plan: dict[str, Any]) -> None:
        """The plan as a Path and as markers (the markers latched for a late RViz)."""
        now = time.time_ns()
        self.path_pub.put(self.tr.encode(self.tr.plan_to_path(plan, now), types.PATH))
        self.markers_pub.put(self.tr.encode(self.tr.plan_to_markers(plan, now), types.MARKERS))
        self.stats["plans_published"] += 1

    def publish_plan_result(self, result: dict[str, Any]) -> None:
        self.publish_plan(result["plan"])

    def _on_body_path(self, result: Any) -> None:
        """The latest body path as a nav_msgs/Path on its own topic (latched: a late RViz gets it too)."""
        self.body_path_pub.put(self.tr.encode(self.tr.body_path_to_path(result, time.time_ns()), types.PATH))
        self.stats["body_paths_published"] += 1

    def _on_feet(self, obj: Any) -> None:
        try:
            feet = Feet.from_dict(obj.get("feet", obj))
        except (KeyError, TypeError, ValueError, AttributeError):
            self.node.count("robot/feet unreadable", str(obj)[:120])
            return
        self._feet = feet
        self._feet_centre = np.asarray(feet.center().position, dtype=float)
        if self.soles is not None:
            self.soles.update(feet)

    def _on_walk_feedback(self, obj: Any) -> None:
        self.state_pub.put(self.tr.encode(self.tr.walk_state(obj), types.STRING))

    def status(self) -> dict[str, Any]:
        """Counters and the last goal's timing, for ``{ns}/ros2/status``."""
        return {"node": self.node.node_token, "domain": self.cfg.domain, "distro": self.cfg.distro,
                **self.stats, "clouds_replaced": self._clouds.replaced, "goals_replaced": self._goals.replaced,
                "dropped": dict(self.node.counters), "health": self.svc.health(),
                "cloud_refusals": dict(self.cloud_refusals), "goal_refusals": self.gate.status(),
                "tf": {"frames": self.tf.frames() if len(self.tf) <= 64 else len(self.tf),
                       "received": dict(self.tf_in.received) if self.tf_in else None,
                       "sole_frames_sent": self.soles.sent if self.soles else None},
                "navigation": rep.progress() if (rep := self._navigation_report()) else None}

    def _navigation_report(self) -> Any:
        w = self.walker.current
        return (w.report if w is not None else None) or self.walker.last_report

    def close(self) -> None:
        """Stop the walk this gateway started (after the step in flight), end its goals, leave the ROS graph."""
        self.walker.stop()
        self.action.close()
        self.navigate.close()
        self.walker.close()
        self.node.close()


def build_parser() -> argparse.ArgumentParser:
    from common.runtime.zenoh_session import add_session_args
    p = argparse.ArgumentParser(prog="footstep service ros2",
                                description="Join a ROS 2 graph (rmw_zenoh) as a node: PointCloud2 and goal poses in, "
                                            "footstep plans, markers and walk state out, a PlanFootsteps action.")
    add_session_args(p)
    p.add_argument("--ros2-config", default=None, metavar="FILE",
                   help="the gateway's YAML (default: ros2/default.yaml of the configuration directories)")
    p.add_argument("--ros2-domain", type=int, default=None, metavar="ID", help="ROS_DOMAIN_ID (default: from the config)")
    p.add_argument("--ros2-namespace", default=None, metavar="NS", help="the node's ROS namespace (default: from the config)")
    p.add_argument("--goal-action", choices=("walk", "plan"), default=None,
                   help="what a goal on the goal topic does (default: from the config)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s ros2 %(levelname)s %(message)s")
    try:
        cfg = GatewayConfig.load(args.ros2_config, domain=args.ros2_domain, namespace=args.ros2_namespace,
                                 goal_action=args.goal_action)
    except (OSError, ValueError, TypeError) as e:
        raise SystemExit(f"footstep service ros2: {e}") from None
    opts = options_from_args(args)
    opts.timestamping = True  # transient-local topics need Zenoh's AdvancedPublisher cache, as rmw_zenoh has it
    svc = Service("ros2", opts)
    gateway = Ros2Gateway(svc, cfg)
    svc.run(on_stop=gateway.close)
    return 0


