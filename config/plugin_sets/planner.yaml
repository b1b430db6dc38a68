# Planner plugin sets (role `planner`). Order is execution order.
plugin_sets:
  default:
    elevation_terrain_model: none
    reachability_state_generator: none
    reachability_polygon: none
    const_step_cost_estimator: none
    euclidean_step_cost_estimator: none
    ground_contact_step_cost_estimator: none
    informed_heuristic: none
    upper_body_collision_check: none
    step_dynamics_post_process: none
    default_step_plan_msg: none
    body_path: grid_body_path
    swing: swept_sole_swing
  rtr:
    elevation_terrain_model: none
    reachability_state_generator: none
    reachability_polygon: none
    rotate_translate_rotate: none
    const_step_cost_estimator: none
    euclidean_step_cost_estimator: none
    ground_contact_step_cost_estimator: none
    informed_heuristic: none
    upper_body_collision_check: none
    step_dynamics_post_process: none
    default_step_plan_msg: none
    body_path: grid_body_path
    swing: swept_sole_swing
  classic:
    elevation_terrain_model: none
    reachability_state_generator: none
    reachability_polygon: none
    const_step_cost_estimator: none
    euclidean_step_cost_estimator: none
    ground_contact_step_cost_estimator: none
    euclidean_heuristic: none
    step_cost_heuristic: none
    step_dynamics_post_process: none
    default_step_plan_msg: none
    body_path: grid_body_path
    swing: swept_sole_swing
  planner_2d:
    elevation_terrain_model: none
    reachability_state_generator: none
    reachability_polygon: none
    const_step_cost_estimator: none
    euclidean_step_cost_estimator: none
    informed_heuristic: none
    foot_collision_check: none
    upper_body_collision_check: none
    occupancy_grid_collision_check: none
    step_dynamics_post_process: none
    default_step_plan_msg: none
    body_path: grid_body_path
    swing: swept_sole_swing
  travel_time:
    elevation_terrain_model: none
    reachability_state_generator: none
    reachability_polygon: none
    travel_time_step_cost_estimator: none
    ground_contact_step_cost_estimator: none
    boundary_step_cost_estimator: none
    euclidean_heuristic: {params: {weight: 0.5}}
    step_dynamics_post_process: none
    default_step_plan_msg: none
    body_path: grid_body_path
    swing: swept_sole_swing
  thormang3:
    elevation_terrain_model: none
    reachability_state_generator: none
    reachability_polygon: none
    const_step_cost_estimator: none
    euclidean_step_cost_estimator: none
    ground_contact_step_cost_estimator: none
    boundary_step_cost_estimator: none
    informed_heuristic: none
    upper_body_collision_check: none
    step_dynamics_post_process: none
    thormang3_step_plan_msg: none
    body_path: grid_body_path
    swing: swept_sole_swing
