"""The planner's plugin types. Every method takes a batch of candidates, so one expansion costs a few numpy calls.

A third-party plugin subclasses one of these, is named in a plugin set (``import: mypkg.mod:MyPlugin``)
and is called by the planner without any change to it. Life cycle: created on a plugin-set load,
``configure(params)`` with the request's parameter set, ``prepare(ctx)`` once per request (heavy
per-request work such as a cost-to-go grid goes here), then the batch methods during the search.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from common.model.errors import ErrorCode
from common.model.messages import Feet, Foot, Pose, Step, StepPlan
from common.pluginlib.params import ParameterSet
from common.pluginlib.plugins import Plugin
from services.planner.core.state import FootPose, Lattice, StepBatch, clamp


class PlanningFailure(Exception):
    """Raised by a plugin's ``prepare`` when the request cannot succeed (e.g. the goal is not connected)."""

    def __init__(self, code: ErrorCode, message: str):
        super().__init__(message)
        self.code = code
        self.message = message


@dataclass
class Robot:
    """The robot numbers every plugin shares, read once per request from the parameter set."""

    foot_size: tuple[float, float] = (0.26, 0.14)
    separation: float = 0.22
    swing_height: float = 0.10
    step_duration: float = 0.63
    upper_body_size: tuple[float, float] = (0.7, 1.1)
    upper_body_shift: tuple[float, float] = (-0.1, 0.0)
    upper_body_margin: float = 0.08  # m kept round the upper-body box when planning (a re-check tests it bare)

    @classmethod
    def from_params(cls, p: ParameterSet) -> Robot:
        return cls(foot_size=(p.get_float("foot/size/x", 0.26), p.get_float("foot/size/y", 0.14)),
                   separation=p.get_float("foot/separation", 0.22),
                   swing_height=p.get_float("step/swing_height", 0.10),
                   step_duration=p.get_float("step/duration", 0.63),
                   upper_body_size=(p.get_float("upper_body/size/x", 0.7), p.get_float("upper_body/size/y", 1.1)),
                   upper_body_shift=(p.get_float("upper_body/origin_shift/x", -0.1),
                                     p.get_float("upper_body/origin_shift/y", 0.0)),
                   upper_body_margin=p.get_float("upper_body/margin", 0.08))


@dataclass
class OccupancyGrid:
    """A 2D occupancy grid (True = occupied), rows = y, cols = x, ``origin`` the corner of cell [0, 0]."""

    resolution: float
    origin: tuple[float, float]
    occupied: np.ndarray

    def occupied_at(self, x: np.ndarray, y: np.ndarray, outside: bool = True) -> np.ndarray:
        """Occupancy of the cells containing the points; ``outside`` for points off the grid."""
        c = np.floor((np.asarray(x) - self.origin[0]) / self.resolution).astype(np.int64)
        r = np.floor((np.asarray(y) - self.origin[1]) / self.resolution).astype(np.int64)
        h, w = self.occupied.shape
        inside = (c >= 0) & (c < w) & (r >= 0) & (r < h)
        vals = self.occupied[clamp(r, 0, h - 1), clamp(c, 0, w - 1)]
        return np.where(inside, vals, outside)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> OccupancyGrid:
        """From ``{resolution, origin: [x, y], data: (H, W) values}``; a value > ``threshold`` (default 70; bool True) is occupied."""
        data = np.asarray(d["data"])
        thr = d.get("threshold", 70)
        occ = data.astype(bool) if data.dtype == bool else data > thr
        return cls(float(d["resolution"]), (float(d["origin"][0]), float(d["origin"][1])), occ)


@dataclass
class PlanningContext:
    """Everything a plugin may read about the current request; built once per request, read-only to plugins."""

    params: ParameterSet
    robot: Robot
    mode: str
    terrain: Any
    lattice: Lattice
    start: Feet
    goal: Feet
    goal_poses: tuple[FootPose, FootPose]
    floor_z: float = 0.0
    occupancy: dict[str, OccupancyGrid] = field(default_factory=dict)
    cache: dict[str, Any] = field(default_factory=dict)

    def goal_foot(self, leg: int) -> FootPose:
        return self.goal_poses[leg]


class PlannerPlugin(Plugin):
    """Base of the planner's plugin types: parameter lookup and the per-request hook."""

    def setting(self, params: ParameterSet, key: str, default: Any) -> Any:
        """``<instance name>/<key>`` of the parameter set, else the plugin set's local param, else ``default``."""
        return params.get(f"{self.name}/{key}", self.param(key, default))

    def prepare(self, ctx: PlanningContext) -> None:
        """Called once per request after ``configure``; may raise PlanningFailure."""

    def reads_swing_start(self, ctx: PlanningContext) -> bool:
        """Whether what this plugin decides about a step (valid or not, its cost) depends on where the swing foot
        starts (``batch.before``). A search state is one foot pose that keeps only its cheapest way in, so
        with such a plugin a plan the search proves optimal may still be beaten (``proven_optimal`` stays
        false). Unknown plugins are assumed to: override with False where it holds."""
        return True


class StateGeneratorPlugin(PlannerPlugin):
    """Proposes where the swing foot may go from a stance."""

    def generate(self, ctx: PlanningContext, stance: FootPose, before: FootPose,
                 leg: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World x, y, yaw arrays of candidate placements of ``leg`` while ``stance`` supports."""
        raise NotImplementedError


class ReachabilityPlugin(PlannerPlugin):
    """Decides which candidate steps the robot's legs can make (all active plugins must agree).

    A plugin whose rule ignores z, roll, pitch and ground contact sets ``terrain_free = True``: the planner
    then applies it before placing the candidates on the terrain, which saves the placement of every step
    it rejects.
    """

    terrain_free: bool = False

    def reachable(self, ctx: PlanningContext, batch: StepBatch) -> np.ndarray:
        """(N,) bool."""
        raise NotImplementedError


@dataclass
class StepCosts:
    """One estimator's answer for a batch: cost = sum(cost) * prod(cost_mult), risk likewise; ``valid`` False rejects."""

    cost: np.ndarray | float = 0.0
    risk: np.ndarray | float = 0.0
    cost_mult: np.ndarray | float = 1.0
    risk_mult: np.ndarray | float = 1.0
    valid: np.ndarray | bool = True


class StepCostEstimatorPlugin(PlannerPlugin):
    """Cost and risk of candidate steps (the planner sums costs and combines risks over every estimator)."""

    def estimate(self, ctx: PlanningContext, batch: StepBatch) -> StepCosts:
        raise NotImplementedError


class HeuristicPlugin(PlannerPlugin):
    """Estimated cost-to-go of candidate feet of ``leg`` (the planner sums heuristics).

    ``stance`` is the other foot, standing while the candidates are placed (it still has to reach its own
    goal foot); heuristics may ignore it, as the original's did.
    """

    def estimate(self, ctx: PlanningContext, leg: int, x: np.ndarray, y: np.ndarray, z: np.ndarray,
                 yaw: np.ndarray, stance: FootPose | None = None) -> np.ndarray:
        raise NotImplementedError


class CollisionCheckPlugin(PlannerPlugin):
    """Rejects candidate steps that collide (foot, body, occupancy)."""

    def free(self, ctx: PlanningContext, batch: StepBatch) -> np.ndarray:
        """(N,) bool: True where the step is collision-free."""
        raise NotImplementedError

    def recheck_free(self, ctx: PlanningContext, batch: StepBatch) -> np.ndarray:
        """``free`` for steps already planned, against a newer map (step control's re-check, an edited plan): a
        check that plans with a safety margin drops it here, so a plan stays valid until the map moves by more
        than the margin. The same as ``free`` unless a plugin says otherwise."""
        return self.free(ctx, batch)


class PostProcessPlugin(PlannerPlugin):
    """Fills execution data (swing height, duration) for candidate steps and for the final plan."""

    def process_batch(self, ctx: PlanningContext, batch: StepBatch) -> np.ndarray | None:
        """Fill ``batch.swing_height``/``step_duration`` in place; may return a (N,) bool of still-valid steps."""
        return None

    def process_plan(self, ctx: PlanningContext, plan: StepPlan) -> StepPlan:
        """Refine the finished plan (its steps are ``Step`` objects with ``data['_before']`` the swing start)."""
        return plan


class StepPlanMsgPlugin(PlannerPlugin):
    """Fills the robot-specific ``data`` of steps and plans (one per set)."""

    singleton = True

    def fill_step(self, ctx: PlanningContext, step: Step, before: FootPose, stance: FootPose) -> None:
        """Set ``step.data`` entries for the robot's walking controller."""

    def fill_plan(self, ctx: PlanningContext, plan: StepPlan) -> None:
        """Set ``plan.data`` entries."""


@dataclass
class Placement:
    """Feet placed on the terrain (arrays, one entry per foot)."""

    z: np.ndarray
    roll: np.ndarray
    pitch: np.ndarray
    support: np.ndarray
    unknown: np.ndarray
    intrusion: np.ndarray
    valid: np.ndarray


#: ``TerrainModelPlugin.place``'s margin for feet the robot already stands on: the contact samples only.
CONTACT_ONLY = -1.0


class TerrainModelPlugin(PlannerPlugin):
    """Places feet on the world model: z, roll, pitch and ground contact (one per set)."""

    singleton = True

    def place(self, ctx: PlanningContext, x: np.ndarray, y: np.ndarray, yaw: np.ndarray,
              margin: float | None = None) -> Placement:
        """Soles at (x, y, yaw) on the terrain; ``margin``: how far round the sole terrain must stay clear (None:
        the margin the search plans with; 0: the bare sole, for re-checks; ``CONTACT_ONLY``: no outline at all,
        for feet the robot already stands on)."""
        raise NotImplementedError

    def support_polygons(self, ctx: PlanningContext, feet: list[Foot]) -> list[list[list[float]]]:
        """Per placed foot, the supported part of its sole in the foot frame (x forward, y left), counter-clockwise,
        judged as ``place`` judges support; this default (a model that knows no better) gives the whole sole."""
        from common.terrain.support_polygon import whole_sole
        return [whole_sole(*ctx.robot.foot_size) for _ in feet]


@dataclass
class BodyPath:
    """A path for the robot's body (stance-centre poses, start first), or why there is none: ``status`` FOUND or
    NO_PATH, ``reason_code`` one word (ENCLOSED, START_BLOCKED, GOAL_BLOCKED, OFF_MAP_LIMIT, TIMEOUT) and
    ``reason`` a sentence; a NO_PATH path ends at the reached point nearest the goal."""

    status: str
    poses: list[Pose]
    reason_code: str = ""
    reason: str = ""
    length_m: float = 0.0
    known_fraction: float = 0.0
    expansions: int = 0

    @property
    def found(self) -> bool:
        return self.status == "FOUND"


class BodyPathPlanner(PlannerPlugin):
    """Finds a 2.5D path for the robot's body over the terrain, before and for the footstep search (one per set):
    it gives navigation its sub-goals towards a far goal, and the footstep search its route. Called beside
    plans, on a private copy configured with the request's parameter set; ``prepare`` is not called for it."""

    singleton = True

    def find(self, terrain: Any, start: Pose, goal: Pose, waypoints: list[Pose], max_time: float) -> BodyPath:
        """The body path from ``start`` through ``waypoints`` in order to ``goal`` on ``terrain`` (None: no map),
        answered within about ``max_time`` seconds."""
        raise NotImplementedError


class SwingPlanner(PlannerPlugin):
    """Plans the swinging foot's path of every step of a finished plan (one per set): ``Step.swing_path`` from
    lift-off to touchdown and ``Step.swing_height``, its apex over the higher foothold. Called after the
    post-processing plugins, before the step message plugin fills the robot's data."""

    singleton = True

    def plan_swings(self, ctx: PlanningContext, plan: StepPlan, before: list[FootPose]) -> StepPlan:
        """Fill each step's swing; ``before[i]`` is where step i's swing foot starts."""
        raise NotImplementedError


PLUGIN_TYPES: tuple[type[PlannerPlugin], ...] = (
    StateGeneratorPlugin, ReachabilityPlugin, StepCostEstimatorPlugin, HeuristicPlugin, CollisionCheckPlugin,
    PostProcessPlugin, StepPlanMsgPlugin, TerrainModelPlugin, BodyPathPlanner, SwingPlanner)
