"""A plugin as a robot team would write it: its own reachability rule, no planner code touched."""
from __future__ import annotations

from services.planner.core.plugin_types import ReachabilityPlugin


class ForwardOnly(ReachabilityPlugin):
    """Never step backwards relative to the stance foot."""

    def reachable(self, ctx, batch):
        return batch.dx >= 0.0
