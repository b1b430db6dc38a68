"""Translation between ROS 2 messages and the project's own, with no Zenoh and no planning in it.

PointCloud2 becomes the terrain's points message, PoseStamped a StepPlanRequest, a StepPlan a nav_msgs/Path and a
MarkerArray of foot boxes coloured by risk, a body path a nav_msgs/Path of its own, step_control feedback the walk-state String, and the PlanFootsteps
action's goal, feedback and result map onto planner requests, feedback and results. Every message is built and
serialised by rosbags (CDR); a message in another frame than the configured world frame is refused.
"""
from __future__ import annotations

import json
import math
import uuid
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from common.model.codec import pack_array
from common.model.messages import Feet, Foot, Pose, StepPlanRequest
from common.runtime import keyspace
from services.ros2 import types, wire
from services.ros2.tf_config import TfConfig

GOAL_ACTIONS = ("walk", "plan")
_FIELD_DTYPES = {7: "<f4", 8: "<f8"}  # PointField FLOAT32, FLOAT64: what x/y/z may be


class Refused(ValueError):
    """A ROS message the gateway will not translate (wrong frame, missing fields); the reason is the message."""


@dataclass
class GatewayConfig:
    """Who the gateway is in the ROS graph and what it maps where (``config/ros2/default.yaml``)."""

    distro: str = "jazzy"
    domain: int = 0
    namespace: str = "/"
    node: str = "footstep"
    enclave: str = "/"
    world_frame: str = "world"
    goal_action: str = "walk"
    points_topic: str = "/points"
    goal_topic: str = "/goal_pose"
    path_topic: str = "footstep_plan"
    body_path_topic: str = "footstep_body_path"
    markers_topic: str = "footstep_markers"
    walk_state_topic: str = "footstep_walk_state"
    action: str = "plan_footsteps"
    navigate_action: str = "navigate_to_pose"
    planning_time: float = 2.0
    sensor_height: float = 1.6
    foot_size: tuple[float, float, float] = (0.26, 0.14, 0.02)
    extra: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> GatewayConfig:
        d = dict(d.get("ros2", d))
        topics = d.pop("topics", {}) or {}
        known = {f for f in cls.__dataclass_fields__ if f != "extra"}
        kw = {k: d.pop(k) for k in list(d) if k in known}
        for role in ("points", "goal", "path", "body_path", "markers", "walk_state"):
            if role in topics:
                kw[f"{role}_topic"] = topics.pop(role)
        if "foot_size" in kw:
            kw["foot_size"] = tuple(float(v) for v in kw["foot_size"])
        cfg = cls(**kw, extra={**d, **topics})
        cfg.check()
        return cfg

    @classmethod
    def load(cls, path: str | Path | None = None, **overrides: Any) -> GatewayConfig:
        """The YAML file (default: ``ros2/default.yaml`` of the configuration layers), then ``overrides``."""
        if path is None:
            from common.pluginlib import config
            path = config.find_file("ros2/default.yaml")
        d = yaml.safe_load(Path(path).read_text(encoding="utf-8")) if path else {}
        d = dict((d or {}).get("ros2", d or {}))
        d.update({k: v for k, v in overrides.items() if v is not None})
        return cls.from_dict(d)

    def check(self) -> None:
        """ValueError naming the first setting rmw_zenoh or the gateway cannot use."""
        if self.distro not in types.DISTROS:
            raise ValueError(f"ros2/distro must be one of {', '.join(types.DISTROS)}, not {self.distro!r}")
        if not 0 <= int(self.domain) <= 232:
            raise ValueError(f"ros2/domain must be a ROS domain id within [0, 232], not {self.domain}")
        if self.goal_action not in GOAL_ACTIONS:
            raise ValueError(f"ros2/goal_action must be one of {', '.join(GOAL_ACTIONS)}, not {self.goal_action!r}")
        if not self.node or "/" in self.node:
            raise ValueError(f"ros2/node must be a plain node name, not {self.node!r}")
        for name in (self.points_topic, self.goal_topic, self.path_topic, self.body_path_topic, self.markers_topic,
                     self.walk_state_topic, self.action, self.navigate_action):
            if not name or not name.strip("/") or "//" in name or any(c in name for c in " %*$#?"):
                raise ValueError(f"ros2: {name!r} is not a valid ROS topic or action name")
        if not self.world_frame:
            raise ValueError("ros2/world_frame must not be empty")
        if not 0 < float(self.planning_time) <= 600:
            raise ValueError("ros2/planning_time must be within (0, 600] s")
        if len(self.foot_size) != 3 or not all(v > 0 for v in self.foot_size):
            raise ValueError("ros2/foot_size must be three positive lengths [x, y, z] in m")
        self.tf  # noqa: B018 - raises ValueError for a bad ros2/tf

    @property
    def tf(self) -> TfConfig:
        """The ``ros2/tf`` settings: TF in and the sole frames out."""
        return TfConfig.from_dict(self.extra.get("tf"))

    def name(self, topic: str) -> str:
        """The fully qualified name of a topic, service or action of the gateway's node."""
        return wire.qualified_name(self.namespace, topic)


def stamp(ns: int) -> tuple[int, int]:
    return ns // 1_000_000_000, ns % 1_000_000_000


class Translator:
    """Builds, serialises and reads the ROS messages of one gateway (one typestore, one config)."""

    def __init__(self, cfg: GatewayConfig):
        self.cfg = cfg
        self.ts = types.typestore(cfg.distro)
        self.T = self.ts.types
        #: brings a goal from its frame into the world frame (``frames.FrameMapper``); None: the world frame only
        self.frames: Any = None

    def warm_up(self) -> None:
        """Serialise and read one message of every type once: rosbags generates its (de)serialisers on first use,
        which costs tens of milliseconds a type, and the first plan of a session should not pay it."""
        step = {"index": 0, "foot": {"leg": "left", "pose": Pose().to_dict()}}
        plan = {"steps": [step]}
        out = [(self.plan_to_path(plan, 0), types.PATH), (self.plan_to_markers(plan, 0), types.MARKERS),
               (self.walk_state({}), types.STRING), (self.action_result({"plan": plan}), f"{types.ACTION}_Result"),
               (self.action_feedback({}, 0.0), f"{types.ACTION}_Feedback")]
        for msg, type_name in out:
            self.decode(self.encode(msg, type_name), type_name)
        for type_name in (types.POINTS, types.POSE, types.TF):
            self.ts.get_msgdef(type_name)

    # ------------------------------------------------------------ CDR

    def encode(self, msg: Any, type_name: str) -> bytes:
        return bytes(self.ts.serialize_cdr(msg, type_name))

    def decode(self, data: bytes | memoryview, type_name: str) -> Any:
        """The message in ``data``; Refused when the bytes are not that type's CDR."""
        try:
            return self.ts.deserialize_cdr(bytes(data), type_name)
        except Exception as e:  # rosbags raises assorted errors on truncated or foreign bytes
            raise Refused(f"not a {type_name} in CDR: {type(e).__name__}: {e}") from None

    # ------------------------------------------------------------ building blocks

    def header(self, stamp_ns: int, frame: str | None = None) -> Any:
        sec, nsec = stamp(stamp_ns)
        return self.T["std_msgs/msg/Header"](stamp=self.T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec),
                                             frame_id=self.cfg.world_frame if frame is None else frame)

    def pose(self, p: Pose) -> Any:
        x, y, z = (float(v) for v in p.position)
        qx, qy, qz, qw = (float(v) for v in p.orientation)
        return self.T["geometry_msgs/msg/Pose"](position=self.T["geometry_msgs/msg/Point"](x=x, y=y, z=z),
                                                orientation=self.T["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz,
                                                                                                   w=qw))

    @staticmethod
    def from_pose(msg: Any) -> Pose:
        """The project's Pose of a geometry_msgs/Pose; Refused for non-finite values or a zero quaternion."""
        q = [msg.orientation.x, msg.orientation.y, msg.orientation.z, msg.orientation.w]
        p = [msg.position.x, msg.position.y, msg.position.z]
        if not all(math.isfinite(v) for v in p + q):
            raise Refused("the pose has non-finite values")
        n = math.sqrt(sum(v * v for v in q))
        if n < 1e-6:
            raise Refused("the pose's quaternion is zero")
        return Pose(np.array(p, dtype=float), np.array([v / n for v in q], dtype=float))

    def world_pose(self, msg: Any, what: str) -> Pose:
        """The world-frame pose of a PoseStamped: through TF (``frames``) when the gateway reads it; Refused when its
        frame cannot be brought into the world frame."""
        pose = self.from_pose(msg.pose)
        if self.frames is None:
            self.check_frame(msg.header.frame_id, what)
            return pose
        st = msg.header.stamp
        return self.frames.goal_pose(msg.header.frame_id, int(st.sec) * 1_000_000_000 + int(st.nanosec), pose, what)

    def check_frame(self, frame: str, what: str) -> None:
        want = self.cfg.world_frame
        if frame.lstrip("/") != want.lstrip("/"):
            raise Refused(f"{what} is in frame {frame!r}; this gateway takes only {want!r} (ros2/world_frame)")

    # ------------------------------------------------------------ inputs

    def cloud_to_points(self, msg: Any, origin: np.ndarray, seq: int = 0,
                        to_world: Callable[[np.ndarray], np.ndarray] | None = None) -> dict[str, Any]:
        """The terrain/points message of a PointCloud2 (x, y, z as float32 or float64 fields, any point layout);
        ``to_world`` maps the points of a cloud in another frame (without it the cloud must be in the world frame)."""
        if to_world is None:
            self.check_frame(msg.header.frame_id, "the point cloud")
        if msg.is_bigendian:
            raise Refused("big-endian point clouds are not supported")
        offsets = {}
        for f in msg.fields:
            if f.name in ("x", "y", "z"):
                if f.datatype not in _FIELD_DTYPES:
                    raise Refused(f"point field {f.name} has datatype {f.datatype}; x, y, z must be FLOAT32 or FLOAT64")
                offsets[f.name] = (int(f.offset), _FIELD_DTYPES[f.datatype])
        if set(offsets) != {"x", "y", "z"}:
            raise Refused(f"the cloud has fields {[f.name for f in msg.fields]}; it needs x, y and z")
        width, height, step, row = int(msg.width), int(msg.height), int(msg.point_step), int(msg.row_step)
        if width * height > keyspace.DEFAULT_MAX_POINTS:
            raise Refused(f"the cloud has {width * height} points; the terrain takes at most "
                          f"{keyspace.DEFAULT_MAX_POINTS}")
        data = np.asarray(msg.data, dtype=np.uint8)
        if step <= 0 or row < width * step or data.size < row * max(height - 1, 0) + width * step:
            raise Refused(f"cloud layout is inconsistent: {width}x{height} points, point_step {step}, row_step {row}, "
                          f"{data.size} bytes")
        if any(off + np.dtype(dt).itemsize > step for off, dt in offsets.values()):
            raise Refused("a point field lies beyond point_step")
        dtype = np.dtype({"names": ["x", "y", "z"], "formats": [offsets[k][1] for k in "xyz"],
                          "offsets": [offsets[k][0] for k in "xyz"], "itemsize": step})
        if row == width * step:
            rec = np.frombuffer(data, dtype=dtype, count=width * height)
        else:
            rows = np.lib.stride_tricks.as_strided(data, shape=(height, width * step), strides=(row, 1))
            rec = np.frombuffer(np.ascontiguousarray(rows), dtype=dtype, count=width * height)
        same = offsets["x"][1] == offsets["y"][1] == offsets["z"][1]
        out_dtype = np.dtype(offsets["x"][1]) if same else np.dtype("<f8")
        pts = np.empty((rec.size, 3), dtype=out_dtype)
        pts[:, 0], pts[:, 1], pts[:, 2] = rec["x"], rec["y"], rec["z"]
        if to_world is not None:
            pts = to_world(pts)
        sec, nsec = msg.header.stamp.sec, msg.header.stamp.nanosec
        return {"points": pack_array(pts), "origin": [float(v) for v in origin], "stamp": sec + nsec * 1e-9,
                "frame": "world", "sensor": "ros2", "seq": int(seq)}

    def goal_to_request(self, msg: Any, start: Feet | None = None, *, time_budget: float | None = None,
                        max_expansions: int = 0, request_id: str | None = None) -> StepPlanRequest:
        """A StepPlanRequest to a PoseStamped goal (the goal stance centre, as RViz's "2D Goal Pose" sets it)."""
        return StepPlanRequest(goal=self.world_pose(msg, "the goal"), start=start,
                               id=request_id or f"ros2-{uuid.uuid4().hex[:12]}",
                               max_planning_time=float(time_budget or self.cfg.planning_time),
                               max_expansions=int(max_expansions))

    # ------------------------------------------------------------ outputs

    def plan_to_path(self, plan: dict[str, Any], stamp_ns: int) -> Any:
        """nav_msgs/Path: one PoseStamped per step (start feet included), each in the world frame."""
        hdr = self.header(stamp_ns)
        poses = [self.T["geometry_msgs/msg/PoseStamped"](header=hdr, pose=self.pose(Pose.from_dict(s["foot"]["pose"])))
                 for s in plan.get("steps", [])]
        return self.T[types.PATH](header=hdr, poses=poses)

    def body_path_to_path(self, result: dict[str, Any], stamp_ns: int) -> Any:
        """nav_msgs/Path of a body path (``planner/body_path/result``): one PoseStamped per stance-centre pose, from
        the start to the goal (for NO_PATH: to the reached point nearest it), in the world frame."""
        hdr = self.header(stamp_ns)
        poses = [self.T["geometry_msgs/msg/PoseStamped"](header=hdr, pose=self.pose(Pose.from_dict(p)))
                 for p in result.get("path", [])]
        return self.T[types.PATH](header=hdr, poses=poses)

    def plan_to_markers(self, plan: dict[str, Any], stamp_ns: int) -> Any:
        """A DELETEALL, then one box per step coloured green (risk 0) to red (risk 1; invalid steps red), and one
        LINE_STRIP (namespace ``swing_paths``, the step's index) per step that carries a swing path."""
        M = self.T["visualization_msgs/msg/Marker"]
        hdr = self.header(stamp_ns)
        markers = [self._marker(hdr, 0, M.DELETEALL, None, (1.0, 1.0, 1.0), (0, 0, 0, 0))]
        sx, sy, sz = self.cfg.foot_size
        for s in plan.get("steps", []):
            risk = 1.0 if not s.get("valid", True) else min(1.0, max(0.0, float(s.get("risk", 0.0))))
            markers.append(self._marker(hdr, int(s["index"]), M.ADD, Pose.from_dict(s["foot"]["pose"]), (sx, sy, sz),
                                        (risk, 1.0 - risk, 0.0, 0.85), text=s["foot"]["leg"]))
        for s in plan.get("steps", []):
            if len(s.get("swing_path", [])) >= 2:
                line = self._marker(hdr, int(s["index"]), M.ADD, None, (0.01, 0.0, 0.0),
                                    (1.0, 0.5, 0.8, 1.0) if s["foot"]["leg"] == "left" else (0.5, 0.85, 1.0, 1.0))
                P = self.T["geometry_msgs/msg/Point"]
                markers.append(replace(line, ns="swing_paths", type=M.LINE_STRIP,
                                       points=[P(x=float(x), y=float(y), z=float(z)) for x, y, z in s["swing_path"]]))
        return self.T[types.MARKERS](markers=markers)

    def _marker(self, hdr: Any, mid: int, action: int, pose: Pose | None, scale: tuple[float, float, float],
                rgba: tuple[float, float, float, float], text: str = "") -> Any:
        T = self.T
        img = T["sensor_msgs/msg/CompressedImage"](header=self.header(0, ""), format="",
                                                   data=np.zeros(0, dtype=np.uint8))
        return T["visualization_msgs/msg/Marker"](
            header=hdr, ns="footsteps", id=mid, type=T["visualization_msgs/msg/Marker"].CUBE, action=action,
            pose=self.pose(pose or Pose()), scale=T["geometry_msgs/msg/Vector3"](x=scale[0], y=scale[1], z=scale[2]),
            color=T["std_msgs/msg/ColorRGBA"](r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3]),
            lifetime=T["builtin_interfaces/msg/Duration"](sec=0, nanosec=0), frame_locked=False, points=[], colors=[],
            texture_resource="", texture=img, uv_coordinates=[], text=text, mesh_resource="",
            mesh_file=T["visualization_msgs/msg/MeshFile"](filename="", data=np.zeros(0, dtype=np.uint8)),
            mesh_use_embedded_materials=False)

    def walk_state(self, feedback: dict[str, Any]) -> Any:
        """std_msgs/String holding step_control's feedback as JSON (state, walk, indices, error, and the navigation's
        waypoints when it walks through any: done, remaining, missed)."""
        keys = ("state", "walk_id", "plan_id", "last_performed", "currently_executing", "first_changeable",
                "queue_size", "stopped", "error_code", "message")
        out = {k: feedback.get(k) for k in keys}
        waypoints = (feedback.get("navigation") or {}).get("waypoints")
        if waypoints:
            out["waypoints"] = waypoints
        return self.T[types.STRING](data=json.dumps(out, sort_keys=True))

    # ------------------------------------------------------------ the PlanFootsteps action

    def footstep(self, step: dict[str, Any]) -> Any:
        F = self.T["footstep_msgs/msg/Footstep"]
        return F(index=int(step["index"]), leg=F.LEFT if step["foot"]["leg"] == "left" else F.RIGHT,
                 pose=self.pose(Pose.from_dict(step["foot"]["pose"])),
                 swing_height=float(step.get("swing_height", 0.0)), step_duration=float(step.get("step_duration", 0.0)),
                 cost=float(step.get("cost", 0.0)), risk=float(step.get("risk", 0.0)),
                 valid=bool(step.get("valid", True)))

    def action_goal_to_request(self, goal: Any, request_id: str) -> StepPlanRequest:
        """The StepPlanRequest of a PlanFootsteps goal, its waypoints too; Refused for a wrong frame or start feet
        that are not one LEFT and one RIGHT."""
        start = None
        if len(goal.start):
            F = self.T["footstep_msgs/msg/Footstep"]
            legs = {int(f.leg): f for f in goal.start}
            if len(goal.start) != 2 or set(legs) != {F.LEFT, F.RIGHT}:
                raise Refused("start must be empty or one LEFT and one RIGHT footstep")
            start = Feet(Foot("left", self.from_pose(legs[F.LEFT].pose)), Foot("right", self.from_pose(legs[F.RIGHT].pose)))
        budget = float(goal.max_planning_time)
        if not math.isfinite(budget) or budget < 0 or budget > 600:
            raise Refused("max_planning_time must be within [0, 600] s")
        request = self.goal_to_request(goal.goal, start, time_budget=budget or None,
                                       max_expansions=int(goal.max_expansions), request_id=request_id)
        for i, wp in enumerate(goal.waypoints):
            request.waypoints.append(self.world_pose(wp, f"waypoint {i}"))
        return request

    def action_feedback(self, fb: dict[str, Any], elapsed: float) -> Any:
        eps = fb.get("epsilon")
        return self.T[f"{types.ACTION}_Feedback"](epsilon=float(eps) if eps is not None else float("nan"),
                                                  expansions=int(fb.get("expansions") or 0), elapsed=float(elapsed))

    def action_result(self, result: dict[str, Any] | None, error: tuple[str, str] | None = None,
                      walk_id: int = -1) -> Any:
        """The PlanFootsteps result of a planner reply (or of an error code and message)."""
        R = self.T[f"{types.ACTION}_Result"]
        plan = (result or {}).get("plan") or {}
        stats = (result or {}).get("stats") or {}
        if error is None and result is not None and not result.get("ok", True):
            err = result.get("error") or {}
            error = (str(result.get("status") or err.get("code") or "NO_SOLUTION"),
                     str(result.get("message") or err.get("message") or ""))
        eps = plan.get("final_epsilon")
        return R(status=error[0] if error else "OK", message=error[1] if error else "",
                 steps=[self.footstep(s) for s in plan.get("steps", [])], cost=float(plan.get("cost", 0.0)),
                 final_epsilon=float(eps) if eps is not None else float("nan"),
                 planning_time=float(stats.get("planning_time", plan.get("planning_time", 0.0)) or 0.0),
                 walk_id=int(walk_id))
