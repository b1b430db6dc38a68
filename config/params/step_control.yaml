# Parameter sets of the step_control role (activate one with the params service, or --param-set).
parameter_sets:
  step_control:
    plugin_set: step_control_sim
    simulation:
      speed_factor: 1.0        # a step takes step_duration x speed_factor seconds
      fail_at_step: -1         # fault injection for tests: -1 = never
      hang_at_step: -1
      seed: 0                  # seeds the landing error below: the same seed walks the same way
      landing:                 # where a simulated foot lands: the planned pose plus (in the step's foot frame)
        sigma: [0.0, 0.0, 0.0] # Gaussian noise: [position m (each horizontal axis), yaw rad, height m]
        bias: [0.0, 0.0, 0.0, 0.0]  # constant [dx, dy, dz, dyaw], e.g. [0, 0.01, 0, 0]: 1 cm to the left
        slip_rate: 0.0         # share of the steps that slip ...
        slip_distance: 0.0     # ... this much further (m, a random direction)
    step_control:
      lookahead: 1             # steps handed to the controller ahead of the one executing (replaceable until
                               # the controller starts them, if it announces starts)
      timeout_factor: 2.0      # a step fails if not done within factor x expected duration + margin
      timeout_margin: 0.5
      max_queue: 10000
      feet_rate: 10.0          # Hz of {ns}/robot/feet and periodic feedback
      start_tolerance: 0.05    # m: a new plan must start from the robot's feet (-1: no check)
      start_yaw_tolerance: 0.15
      landing_tolerance: [0.04, 0.10, 0.04]  # [position m, yaw rad, height m]: a landing this close to its plan
                               # is on plan; a farther one is reported off and the navigation re-anchors on it
      max_adjustment: 0.03     # m: a step that the actual stance cannot reach by a little is moved this far at
                               # most, to the nearest pose it can (and the next step from it), instead of holding
                               # for a replan; the map check still accepts it first. 0: always hold
      max_adjustment_yaw: 0.1  # rad the same step may be turned as well (a foot that landed turned)
      max_hold: 30.0           # s: a step held (the actual stance cannot reach it, the map rejects it) that no
                               # stitched plan replaces within this long ends the walk FAILED, saying why
      map_check: true          # every new {ns}/terrain/update version re-checks the queued steps with the
                               # planner's own checks (planner/update_plan); a step it rejects is never sent
      map_check_timeout: 1.0   # s a check may take (the planner's map catching up, then the check)
      map_check_lag: 0.5       # s: a step is sent on a verdict of a map version replaced less than this long
                               # ago (the planner takes each version a few tenths of a second after step
                               # control hears of it); 0: only on the newest version
    stitching:
      check_reachability: true # every step of a plan is checked with the reachability model (step polygon,
                               # yaw, height, tilt) of the parameter set it was planned with: the planner's rule
  step_control_bridge:
    inherit: step_control
    plugin_set: step_control_bridge
    bridge:
      time_factor: 1.0         # expected duration = step_duration x time_factor (for the timeout)
