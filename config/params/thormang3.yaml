# ROBOTIS THOR-MANG 3 with the original's preview_walking parameters.
parameter_sets:
  thormang3:
    plugin_set: thormang3
    robot: thormang3
    foot:
      size: {x: 0.22, y: 0.15, z: 0.015}
      separation: 0.217
    upper_body:
      size: {x: 0.7, y: 1.1, z: 1.5}
      origin_shift: {x: -0.1, y: 0.0}
      min_height: 0.5
    step_range:
      x: [0.0, -0.10, -0.08, -0.05, 0.05, 0.10, 0.13]
      y: [0.18, 0.18, 0.25, 0.30, 0.30, 0.25, 0.18]
      yaw: [-0.05, 0.30]
      sampling: 0.02
    max_step_height: 0.20
    max_roll: 0.25
    max_pitch: 0.25
    collision_check:
      cell_size: 0.01
      num_angle_bins: 64
    step:
      swing_height: 0.05    # the flat apex: the swing planner raises it only where the terrain needs
      max_swing_height: 0.25
      duration: 1.0             # nominal step time of the search's candidates (no cost reads it)
      transfer_duration: 0.20   # s of double support after each touchdown (the original's sway_duration)
      min_swing_duration: 0.60  # s: a planned swing takes its path length / max_foot_speed,
      max_swing_duration: 1.60  #    clamped to these (common/walking/step_timing.py)
      max_foot_speed: 0.50      # m/s of the sole along its swing path
    swing:   # the swing planner (swept_sole_swing): the sole's box swept along the path clears the map by this
      clearance: 0.04   # 5 cm less the fused map's noise (its small steps see more of it): the flat apex stays within 6 cm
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
      max_planning_time: 5.0
      max_risk: 1.0
      feedback_rate: 10.0
      region_margin: 1.0
      # its 1 cm x 64-bin lattice has 4x atlas's states per square metre: a 30 m walk's region holds 91M
      # (measured: 0.77 GB resident planning it; the search arrays are paged in only where touched)
      max_states: 100000000
    body_path:   # the body path over the map's traversability (planner/body_path), for far goals
      cell_size: 0.10
      max_slope: 0.25
      max_step_height: 0.20
      unknown_cost: 1.0   # extra cost per metre over unmapped ground (the goal may lie beyond the map)
      clearance: 0.25     # m from a riser or slope the body keeps (half its narrowest walking width)
      min_distance: 3.0   # m: navigation walks along a body path to goals farther than this
      margin: 2.0         # m round start, waypoints and goal: the bounded search area
      max_cells: 400000
    goal_tolerance: {xy: 0.04, yaw: 0.06}
    start_tolerance: {z: 0.05, intrusion: 0.03}
    const_step_cost_estimator: {step_cost: 0.1}
    informed_heuristic: {heading_cost: 0.3}
    euclidean_step_cost_estimator: {rotation_weight: 0.2}
    boundary_step_cost_estimator:
      max_diff_z: 0.20
      long_step_dist: 0.30
      min_yaw_seperation_enlargement: 0.2
      yaw_enlarged_min_seperation: 0.23
      cost_roll_abs: 0.5
      cost_pitch_abs: 0.3
      cost_yaw_rel: 2.0
      cost_height_diff_rel: 0.5
