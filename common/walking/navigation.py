"""Navigation: walk to a goal the sensor cannot see yet, continuously, with every replan stitched in.

The loop (DESIGN section 16), as pure logic over a small ``NavigationLink`` (the service calls; the Zenoh one is
``common.walking.zenoh_link``), so it runs the same under the CLI, the demo, the ROS 2 gateway and tests:

- plan to the farthest stance on the line to the goal that the planner's own goal check accepts now;
- while walking, whenever the map grew, replan from a pivot step that is not sent yet, chosen so the time until
  it is sent covers the replan (its budget is that time less a margin); the replan starts from the pivot stance
  with the other leg moving first, is checked with the rule step control applies (``stitch_steps`` with the
  plan's reachability model) and is sent as an update, stitched at the pivot;
- a replan that runs out of time hands over the best plan found so far (the planner's partial plan);
- the queue never runs dry while a replan is pending: when no unsent step leaves time enough, the walk is
  paused before its last step (the robot stands, one walk), the replan is stitched and the walk resumed; the
  wait is reported;
- once the plan ends at the goal no more replans are made for a grown map (counted as skipped);
- every replan starts from the stance as the feet actually landed (step control's ``landings``), and a step
  step control holds, a queued step the newest map rejects and a landing off its plan are replanned for at
  once, whatever the plan's goal (DESIGN section 18).
- the walk passes through waypoints in order without stopping (a plan that reaches one goes on from its last
  step) and reports which are done, remaining and missed (with the reason);
- a far goal (beyond the set's ``body_path/min_distance``) whose straight line gives no plan follows the planner's
  body path (``planner/body_path``), re-asked as the map grows; beyond ``body_path_first`` (8 m) the body path's
  stances come first (the straight line to a goal round corners leads into walls); when the plans are stuck and the body path says
  NO_PATH, the walk stops at the reachable stance nearest the goal with that reason.

The pieces: ``navigation_link`` (the link, the settings, a plan answer), ``goal_choice`` (where a plan heads),
``replanning`` (the replan loop), ``replan_holds`` (its holds, stands and give-ups), ``walk_clock`` (``WalkClock``), ``reanchoring`` (the actual landings and what calls for a
replan now), ``walk_driver`` (``Navigator``), ``walk_targets`` (the leg a plan heads for), ``waypoints``,
``body_route`` (the body path and stances along it) and ``walk_report`` (``NavigationReport``). This module is the
public entry: it names what a caller needs.
"""
from __future__ import annotations

from common.walking.navigation_link import NavigationLink, NavigationSettings, PlanOutcome, error_outcome
from common.walking.walk_driver import Navigator
from common.walking.walk_report import NavigationReport

__all__ = ["NavigationLink", "NavigationReport", "NavigationSettings", "Navigator", "PlanOutcome", "error_outcome"]
