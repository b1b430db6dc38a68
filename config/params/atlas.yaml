# Atlas-sized humanoid: the original framework's default robot and planner parameters.
parameter_sets:
  default:
    plugin_set: default
    robot: atlas
    foot:
      size: {x: 0.26, y: 0.14, z: 0.0508}
      separation: 0.22
    upper_body:
      size: {x: 0.7, y: 1.1, z: 1.95}
      origin_shift: {x: -0.1, y: 0.0}
      min_height: 0.6
    step_range:
      x: [0.00, -0.20, -0.17, -0.13, 0.13, 0.20, 0.38]
      y: [0.20, 0.25, 0.30, 0.35, 0.35, 0.30, 0.20]
      yaw: [-0.30, 0.40]
      sampling: 0.04
    max_step_height: 0.20
    max_roll: 0.35
    max_pitch: 0.35
    collision_check:
      cell_size: 0.02
      num_angle_bins: 32
    step:
      swing_height: 0.05    # the flat apex: the swing planner raises it only where the terrain needs
      max_swing_height: 0.35
      duration: 0.63            # nominal step time of the search's candidates (no cost reads it)
      transfer_duration: 0.10   # s of double support after each touchdown (the original's sway_duration)
      min_swing_duration: 0.40  # s: a planned swing takes its path length / max_foot_speed,
      max_swing_duration: 1.50  #    clamped to these (common/walking/step_timing.py)
      max_foot_speed: 1.30      # m/s of the sole along its swing path
    swing:   # the swing planner (swept_sole_swing): the sole's box swept along the path clears the map by this
      clearance: 0.045   # 5 cm less the fused map's noise: the flat apex stays within 6 cm of the ground
      max_waypoints: 4
    foot_contact_support:
      minimal_support: 0.85
      max_intrusion_z: 0.01
      max_ground_clearance: 0.02
      samples: [6, 4]
      refine_samples: [16, 12]
      max_settle: 0.02
      max_unknown: 0.25
      unknown_risk: 1.0
    search:
      initial_epsilon: 8.0
      decrease_epsilon: 1.0
      max_planning_time: 2.0
      max_risk: 1.0
      feedback_rate: 10.0
      region_margin: 1.5
    body_path:   # the body path over the map's traversability (planner/body_path), for far goals
      cell_size: 0.10
      max_slope: 0.35
      max_step_height: 0.20
      unknown_cost: 1.0   # extra cost per metre over unmapped ground (the goal may lie beyond the map)
      clearance: 0.25     # m from a riser or slope the body keeps (half its narrowest walking width)
      min_distance: 3.0   # m: navigation walks along a body path to goals farther than this
      margin: 2.0         # m round start, waypoints and goal: the bounded search area
      max_cells: 400000
    goal_tolerance: {xy: 0.05, yaw: 0.1}
    start_tolerance: {z: 0.12, intrusion: 0.05}   # the robot stands there: trust it over a few cm of map error
    const_step_cost_estimator: {step_cost: 0.1}
    informed_heuristic: {heading_cost: 0.3}
    euclidean_step_cost_estimator: {rotation_weight: 0.2}
  rtr:
    inherit: default
    plugin_set: rtr
  atlas_2d:
    inherit: default
    plugin_set: planner_2d
