"""The executor's settings (``step_control/*`` and ``stitching/*`` of the parameter set) and where it finds the
reachability model to check a plan with."""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from common.model.messages import StepPlan
from common.pluginlib.params import FromParams, ParameterSet, read_settings, setting
from common.walking.reachability import ReachabilityModel
from common.walking.reachability_sets import ReachabilitySets
from services.step_control.landings import LandingTolerance


@dataclass
class ExecutorParams(FromParams):
    """Timing and safety settings of the executor (``step_control/*`` and ``stitching/*`` of the parameter set)."""

    lookahead: int = setting("step_control/lookahead", 1)
    timeout_factor: float = setting("step_control/timeout_factor", 2.0)
    timeout_margin: float = setting("step_control/timeout_margin", 0.5)
    max_queue: int = setting("step_control/max_queue", 10000)
    check_reachability: bool = setting("stitching/check_reachability", True)
    start_tolerance: float = setting("step_control/start_tolerance", 0.05)
    start_yaw_tolerance: float = setting("step_control/start_yaw_tolerance", 0.15)
    landing_tolerance: LandingTolerance = field(default_factory=LandingTolerance)
    max_hold: float = setting("step_control/max_hold", 30.0)
    map_check: bool = setting("step_control/map_check", True)
    map_check_timeout: float = setting("step_control/map_check_timeout", 1.0)
    map_check_lag: float = setting("step_control/map_check_lag", 0.5)
    max_adjustment: float = setting("step_control/max_adjustment", 0.03)
    max_adjustment_yaw: float = setting("step_control/max_adjustment_yaw", 0.1)

    @classmethod
    def from_params(cls, p: ParameterSet) -> ExecutorParams:
        """Read and check the settings; ValueError names a bad one."""
        out = read_settings(cls, p, landing_tolerance=LandingTolerance.from_list(
            p.get_floats("step_control/landing_tolerance", [0.04, 0.10, 0.04])))
        if out.lookahead < 1:
            raise ValueError("step_control/lookahead must be >= 1")
        if out.timeout_factor <= 0 or out.timeout_margin < 0:
            raise ValueError("step_control/timeout_factor must be > 0 and timeout_margin >= 0")
        if not out.max_hold > 0 or not out.map_check_timeout > 0:
            raise ValueError("step_control/max_hold and step_control/map_check_timeout must be > 0 s")
        if not 0.0 <= out.map_check_lag <= 5.0:
            raise ValueError("step_control/map_check_lag must be within [0, 5] s")
        if not 0.0 <= out.max_adjustment <= 0.1:
            raise ValueError("step_control/max_adjustment must be within [0, 0.1] m")
        if not 0.0 <= out.max_adjustment_yaw <= 0.5:
            raise ValueError("step_control/max_adjustment_yaw must be within [0, 0.5] rad")
        return out


#: The reachability model to check a plan with (the one of the parameter set it was planned with).
ReachabilityFor = Callable[[StepPlan], ReachabilityModel]


def shipped_reachability() -> ReachabilityFor:
    """Reachability by the shipped parameter set a plan names (``default`` when it names none), for an executor
    without a params service: the same lookup the service makes, without the fetch."""
    from common.pluginlib.config import parameter_sets
    return ReachabilitySets(shipped=parameter_sets).model_for

