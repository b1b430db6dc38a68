# A kid-sized humanoid (about 0.6 m tall, e.g. a RoboCup kid-size robot): small feet, short steps.
parameter_sets:
  small_humanoid:
    plugin_set: default
    robot: small_humanoid
    foot:
      size: {x: 0.12, y: 0.07, z: 0.01}
      separation: 0.10
    upper_body:
      size: {x: 0.25, y: 0.35, z: 0.6}
      origin_shift: {x: -0.02, y: 0.0}
      min_height: 0.25
    step_range:
      x: [0.00, -0.08, -0.07, -0.05, 0.05, 0.08, 0.15]
      y: [0.09, 0.11, 0.13, 0.16, 0.16, 0.13, 0.09]
      yaw: [-0.25, 0.35]
      sampling: 0.02
    max_step_height: 0.05
    max_roll: 0.25
    max_pitch: 0.25
    collision_check:
      cell_size: 0.01
      num_angle_bins: 32
    step:
      swing_height: 0.04    # the flat apex: the swing planner raises it only where the terrain needs
      max_swing_height: 0.08
      duration: 0.4             # nominal step time of the search's candidates (no cost reads it)
      transfer_duration: 0.05   # s of double support after each touchdown (the original's sway_duration)
      min_swing_duration: 0.25  # s: a planned swing takes its path length / max_foot_speed,
      max_swing_duration: 0.80  #    clamped to these (common/walking/step_timing.py)
      max_foot_speed: 0.70      # m/s of the sole along its swing path
    swing:   # the swing planner (swept_sole_swing): the sole's box swept along the path clears the map by this
      clearance: 0.04
      max_waypoints: 4
    foot_contact_support:
      minimal_support: 0.85
      max_intrusion_z: 0.005
      max_ground_clearance: 0.01
      samples: [6, 4]
      refine_samples: [16, 12]
      max_settle: 0.01
      max_unknown: 0.25
      unknown_risk: 1.0
    search:
      initial_epsilon: 8.0
      decrease_epsilon: 1.0
      max_planning_time: 2.0
      max_risk: 1.0
      feedback_rate: 10.0
      region_margin: 0.6
    body_path:   # the body path over the map's traversability (planner/body_path), for far goals
      cell_size: 0.04
      max_slope: 0.25
      max_step_height: 0.05
      unknown_cost: 1.0   # extra cost per metre over unmapped ground (the goal may lie beyond the map)
      clearance: 0.10     # m from a riser or slope the body keeps (half its narrowest walking width)
      min_distance: 1.5   # m: navigation walks along a body path to goals farther than this
      margin: 1.0         # m round start, waypoints and goal: the bounded search area
      max_cells: 400000
    goal_tolerance: {xy: 0.03, yaw: 0.1}
    start_tolerance: {z: 0.03, intrusion: 0.015}
    const_step_cost_estimator: {step_cost: 0.05}
    informed_heuristic: {step_cost: 0.05, heading_cost: 0.3}   # its guide grid follows its 0.07 m sole and 0.15 m step
    euclidean_step_cost_estimator: {rotation_weight: 0.2}
