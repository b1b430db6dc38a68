"""Each step's supported sole polygon (``Step.support_polygon``), from the request's terrain model plugin."""
from __future__ import annotations

from collections.abc import Sequence

from common.model.messages import Step
from services.planner.core.plugin_types import PlanningContext, TerrainModelPlugin


def fill_support_polygons(ctx: PlanningContext, terrain: TerrainModelPlugin | None, steps: Sequence[Step]) -> None:
    """Set ``support_polygon`` of every step at its pose (in one batch); without a terrain model, the whole sole."""
    if not steps:
        return
    model = terrain if terrain is not None else TerrainModelPlugin("whole_sole")
    for s, poly in zip(steps, model.support_polygons(ctx, [s.foot for s in steps])):
        s.support_polygon = poly
