"""Step cost estimators: constant, euclidean, ground contact, boundary and travel time (batched)."""
from __future__ import annotations

import numpy as np

from common.model.geometry import wrap_angle
from common.pluginlib.params import ParameterSet
from common.pluginlib.plugins import PluginError
from services.planner.core.plugin_types import PlanningContext, StepCostEstimatorPlugin, StepCosts
from services.planner.core.state import LEFT, StepBatch, clamp
from services.planner.heuristic.cost_bound import CostBound


class ConstStepCost(StepCostEstimatorPlugin):
    """A fixed cost per step, so plans prefer fewer steps.

    Compiled search: restated in ``search/fused_expand._reach_and_cost``; a change to this rule goes there too.
    """

    lookup_name = "const_step_cost_estimator"

    def configure(self, params: ParameterSet) -> None:
        self.step_cost = float(self.setting(params, "step_cost", 0.1))

    def reads_swing_start(self, ctx: PlanningContext) -> bool:
        return False

    def estimate(self, ctx: PlanningContext, batch: StepBatch) -> StepCosts:
        return StepCosts(cost=np.full(len(batch), self.step_cost))

    def lower_bound(self) -> CostBound:
        return CostBound(per_step=self.step_cost, exact=self.step_cost >= 0)


class EuclideanStepCost(StepCostEstimatorPlugin):
    """Half the swing foot's 3D travel (about the body's travel), plus ``rotation_weight`` per radian the
    swing foot turns (0 by default, as the original; a small value stops plans from wiggling).

    Compiled search: restated in ``search/fused_expand._reach_and_cost``; a change to this rule goes there too.
    """

    lookup_name = "euclidean_step_cost_estimator"

    def configure(self, params: ParameterSet) -> None:
        self.weight = float(self.setting(params, "weight", 0.5))
        self.rotation = float(self.setting(params, "rotation_weight", 0.0))

    def reads_swing_start(self, ctx: PlanningContext) -> bool:
        """The swing foot's travel from where it starts."""
        return self.weight != 0.0 or self.rotation != 0.0

    def estimate(self, ctx: PlanningContext, batch: StepBatch) -> StepCosts:
        b = batch.before
        d = np.sqrt((batch.x - b.x) ** 2 + (batch.y - b.y) ** 2 + (batch.z - b.z) ** 2)
        cost = self.weight * d
        if self.rotation:
            cost = cost + self.rotation * np.abs(wrap_angle(batch.yaw - b.yaw))
        return StepCosts(cost=cost)

    def lower_bound(self) -> CostBound:
        """3D travel >= horizontal travel; the turn is charged as is."""
        return CostBound(per_metre=self.weight, per_radian=self.rotation, exact=self.weight >= 0 and self.rotation >= 0)


class GroundContactStepCost(StepCostEstimatorPlugin):
    """Partly supported soles cost and risk more (x 1/support); below the minimal support they are rejected.

    Unknown terrain under the sole adds its own risk (``unknown_risk`` per unit of unknown fraction).

    Compiled search: restated in ``search/fused_expand._reach_and_cost``; a change to this rule goes there too.
    """

    lookup_name = "ground_contact_step_cost_estimator"

    def configure(self, params: ParameterSet) -> None:
        self.min_support = params.get_float("foot_contact_support/minimal_support", 0.85)
        self.unknown_risk = params.get_float("foot_contact_support/unknown_risk", 1.0)

    def reads_swing_start(self, ctx: PlanningContext) -> bool:
        return False

    def estimate(self, ctx: PlanningContext, batch: StepBatch) -> StepCosts:
        s = clamp(batch.support, 1e-6, 1.0)
        mult = np.where(s < 1.0, 1.0 / s, 1.0)
        return StepCosts(cost_mult=mult, risk_mult=mult, risk=self.unknown_risk * batch.unknown,
                         valid=batch.support >= self.min_support)

    def lower_bound(self) -> CostBound:
        """Adds nothing and multiplies by 1 / support >= 1."""
        return CostBound()


class BoundaryStepCost(StepCostEstimatorPlugin):
    """The original's boundary estimator: hard limits on height change and narrow turning stances, risk from
    long steps, tilt, increasing turn rate and height change; cost = risk squared.

    Compiled search: restated in ``search/fused_expand._reach_and_cost``; a change to this rule goes there too.
    """

    lookup_name = "boundary_step_cost_estimator"

    def configure(self, params: ParameterSet) -> None:
        g = lambda k, d: float(self.setting(params, k, d))
        self.max_diff_z = g("max_diff_z", 0.20)
        self.long_step = g("long_step_dist", 0.30)
        self.min_yaw_sep = g("min_yaw_seperation_enlargement", 0.2)
        self.yaw_min_sep = g("yaw_enlarged_min_seperation", 0.23)
        self.roll = g("cost_roll_abs", 0.5)
        self.pitch = g("cost_pitch_abs", 0.3)
        self.yaw_rel = g("cost_yaw_rel", 2.0)
        self.height = g("cost_height_diff_rel", 0.5)

    def estimate(self, ctx: PlanningContext, batch: StepBatch) -> StepCosts:
        valid = (np.abs(batch.dz) < self.max_diff_z) & ~(
            (np.abs(batch.dyaw) >= self.min_yaw_sep) & (np.abs(batch.dy) <= self.yaw_min_sep))
        sign = 1.0 if batch.leg == LEFT else -1.0
        prev = -sign * float(wrap_angle(batch.stance.yaw - batch.before.yaw))
        cur = batch.dyaw
        grow = np.where((np.sign(cur) == np.sign(prev)) | (prev == 0.0), np.maximum(np.abs(cur) - abs(prev), 0.0), 0.0)
        risk = (np.maximum(0.0, batch.dx - self.long_step) + self.roll * np.abs(batch.roll)
                + self.pitch * np.abs(batch.pitch) + self.yaw_rel * grow + self.height * np.abs(batch.dz))
        return StepCosts(cost=risk * risk, risk=risk, valid=valid)

    def lower_bound(self) -> CostBound:
        """risk squared is never negative."""
        return CostBound()


def _parabola(dx: np.ndarray, dy: np.ndarray, yaw: float, a: float, b: float, const: float) -> np.ndarray:
    """x^2/a + y^2/b + const of a world displacement expressed in a frame with the given yaw."""
    c, s = np.cos(yaw), np.sin(yaw)
    lx, ly = c * dx + s * dy, -s * dx + c * dy
    return lx * lx / a + ly * ly / b + const


class TravelTimeStepCost(StepCostEstimatorPlugin):
    """Expected time of a step: sway (before -> stance) plus swing (before -> after), each a parabola of the
    distance plus a constant. The parabola parameters must be positive (the original's defaults divided by 0)."""

    lookup_name = "travel_time_step_cost_estimator"

    def configure(self, params: ParameterSet) -> None:
        vals = {}
        for phase, (a, b, c) in {"sway": (3.0, 1.0, 0.1), "swing": (1.5, 0.5, 0.5)}.items():
            vals[phase] = tuple(float(self.setting(params, f"{phase}/{k}", d))
                                for k, d in (("parabol_a", a), ("parabol_b", b), ("const_time", c)))
            if vals[phase][0] <= 0 or vals[phase][1] <= 0:
                raise PluginError(f"{self.name}: {phase}/parabol_a and parabol_b must be > 0")
        self.sway, self.swing = vals["sway"], vals["swing"]

    def estimate(self, ctx: PlanningContext, batch: StepBatch) -> StepCosts:
        b, s = batch.before, batch.stance
        sway = _parabola(np.full(len(batch), s.x - b.x), np.full(len(batch), s.y - b.y), s.yaw, *self.sway)
        swing = _parabola(batch.x - b.x, batch.y - b.y, s.yaw, *self.swing)
        return StepCosts(cost=sway + swing)

    def lower_bound(self) -> CostBound:
        """At least the two constant times (the parabolas are never negative)."""
        c = self.sway[2] + self.swing[2]
        return CostBound(per_step=max(c, 0.0), exact=c >= 0 and self.sway[2] >= 0 and self.swing[2] >= 0)


PLUGINS = [ConstStepCost, EuclideanStepCost, GroundContactStepCost, BoundaryStepCost, TravelTimeStepCost]
