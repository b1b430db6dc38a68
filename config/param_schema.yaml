# Declared parameters: the type and range of every key a parameter set may hold. The params service checks
# each change against this before storing it (unknown keys are refused with a did-you-mean).
#   type: number | integer | boolean | string | numbers | integers   (numbers/integers: a list)
#   min / max: inclusive bounds (of each item for lists); exclusive_min: the bound itself is refused
#   items / min_items: list length; enum: the strings a string may be
# Keys under the instance name of any plugin of a plugin set (config/plugin_sets) are that plugin's own
# settings (``<instance>/<key>``) and are accepted; they are type-checked only when declared here.
# A robot team's own config tree (FOOTSTEP_CONFIG) carries its own copy of this file.
open_sections: [custom]
parameters:
  plugin_set: {type: string}
  robot: {type: string}
  inherit: {type: string}
  obstacle_height: {type: number, min: 0, max: 2}
  foot/size/x: {type: number, exclusive_min: 0, max: 2}
  foot/size/y: {type: number, exclusive_min: 0, max: 2}
  foot/size/z: {type: number, min: 0, max: 1}
  foot/separation: {type: number, exclusive_min: 0, max: 2}
  upper_body/size/x: {type: number, min: 0, max: 5}
  upper_body/size/y: {type: number, min: 0, max: 5}
  upper_body/size/z: {type: number, min: 0, max: 5}
  upper_body/origin_shift/x: {type: number, min: -2, max: 2}
  upper_body/origin_shift/y: {type: number, min: -2, max: 2}
  upper_body/min_height: {type: number, min: 0, max: 5}
  upper_body/margin: {type: number, min: 0, max: 0.5}
  step_range/x: {type: numbers, min_items: 3, min: -2, max: 2}
  step_range/y: {type: numbers, min_items: 3, min: -2, max: 2}
  step_range/yaw: {type: numbers, items: 2, min: -3.15, max: 3.15}
  step_range/sampling: {type: number, min: 0.001, max: 1}
  max_step_height: {type: number, min: 0, max: 2}
  max_roll: {type: number, min: 0, max: 1.58}
  max_pitch: {type: number, min: 0, max: 1.58}
  collision_check/cell_size: {type: number, min: 0.001, max: 1}
  collision_check/num_angle_bins: {type: integer, min: 4, max: 1024}
  step/swing_height: {type: number, min: 0, max: 1}
  step/max_swing_height: {type: number, min: 0, max: 2}
  step/duration: {type: number, exclusive_min: 0, max: 10}
  step/transfer_duration: {type: number, min: 0, max: 10}
  step/min_swing_duration: {type: number, exclusive_min: 0, max: 10}
  step/max_swing_duration: {type: number, exclusive_min: 0, max: 10}
  step/max_foot_speed: {type: number, exclusive_min: 0, max: 20}
  swing/clearance: {type: number, min: 0, max: 1}
  swing/max_waypoints: {type: integer, min: 2, max: 4}
  foot_contact_support/minimal_support: {type: number, min: 0, max: 1}
  foot_contact_support/max_intrusion_z: {type: number, min: 0, max: 1}
  foot_contact_support/max_ground_clearance: {type: number, min: 0, max: 1}
  foot_contact_support/samples: {type: integers, items: 2, min: 1, max: 64}
  foot_contact_support/refine_samples: {type: integers, items: 2, min: 1, max: 128}
  foot_contact_support/max_settle: {type: number, min: 0, max: 1}
  foot_contact_support/max_unknown: {type: number, min: 0, max: 1}
  foot_contact_support/support_margin: {type: number, min: 0, max: 1}
  foot_contact_support/collision_margin: {type: number, min: 0, max: 0.2}
  foot_contact_support/unknown_risk: {type: number, min: 0, max: 10}
  search/initial_epsilon: {type: number, min: 1, max: 1000}
  search/decrease_epsilon: {type: number, exclusive_min: 0, max: 1000}
  search/max_planning_time: {type: number, exclusive_min: 0, max: 3600}
  search/max_risk: {type: number, min: 0, max: 1}
  search/feedback_rate: {type: number, min: 0, max: 1000}
  search/region_margin: {type: number, min: 0, max: 100}
  search/max_states: {type: integer, min: 1, max: 100000000}
  search/compiled: {type: boolean}
  search/defer_cell: {type: number, min: 0, max: 10}
  body_path/cell_size: {type: number, min: 0.02, max: 1}
  body_path/max_slope: {type: number, min: 0, max: 1.58}
  body_path/max_step_height: {type: number, min: 0, max: 2}
  body_path/unknown_cost: {type: number, min: 0, max: 100}
  body_path/clearance: {type: number, min: 0, max: 5}
  body_path/min_distance: {type: number, min: 0, max: 10000}
  body_path/margin: {type: number, min: 0, max: 100}
  body_path/max_cells: {type: integer, min: 100, max: 10000000}
  informed_heuristic/body_path_weight: {type: number, min: 0, max: 100}
  informed_heuristic/body_path_width: {type: number, exclusive_min: 0, max: 10}
  goal_tolerance/xy: {type: number, min: 0, max: 10}
  goal_tolerance/yaw: {type: number, min: 0, max: 3.15}
  start_tolerance/z: {type: number, min: 0, max: 1}
  start_tolerance/intrusion: {type: number, min: 0, max: 1}
  const_step_cost_estimator/step_cost: {type: number, min: 0, max: 100}
  euclidean_step_cost_estimator/rotation_weight: {type: number, min: 0, max: 100}
  informed_heuristic/heading_cost: {type: number, min: 0, max: 100}
  informed_heuristic/edge_length: {type: number, exclusive_min: 0, max: 10}
  informed_heuristic/resolution: {type: number, exclusive_min: 0, max: 10}
  informed_heuristic/step_cost: {type: number, min: 0, max: 100}
  informed_heuristic/table/lattice: {type: boolean}
  informed_heuristic/table/lattice_radius: {type: number, exclusive_min: 0, max: 10}
  informed_heuristic/table/lattice_cells: {type: number, min: 1000, max: 100000000}
  boundary_step_cost_estimator/max_diff_z: {type: number, min: 0, max: 2}
  boundary_step_cost_estimator/long_step_dist: {type: number, min: 0, max: 2}
  boundary_step_cost_estimator/min_yaw_seperation_enlargement: {type: number, min: 0, max: 3.15}
  boundary_step_cost_estimator/yaw_enlarged_min_seperation: {type: number, min: 0, max: 2}
  boundary_step_cost_estimator/cost_roll_abs: {type: number, min: 0, max: 100}
  boundary_step_cost_estimator/cost_pitch_abs: {type: number, min: 0, max: 100}
  boundary_step_cost_estimator/cost_yaw_rel: {type: number, min: 0, max: 100}
  boundary_step_cost_estimator/cost_height_diff_rel: {type: number, min: 0, max: 100}
  simulation/speed_factor: {type: number, min: 0, max: 100}
  simulation/fail_at_step: {type: integer, min: -1}
  simulation/hang_at_step: {type: integer, min: -1}
  simulation/seed: {type: integer, min: 0, max: 4294967295}
  simulation/landing/sigma: {type: numbers, items: 3, min: 0, max: 1}
  simulation/landing/bias: {type: numbers, items: 4, min: -1, max: 1}
  simulation/landing/slip_rate: {type: number, min: 0, max: 1}
  simulation/landing/slip_distance: {type: number, min: 0, max: 1}
  bridge/time_factor: {type: number, exclusive_min: 0, max: 100}
  step_control/lookahead: {type: integer, min: 1, max: 1000}
  step_control/timeout_factor: {type: number, exclusive_min: 0, max: 100}
  step_control/timeout_margin: {type: number, min: 0, max: 3600}
  step_control/max_queue: {type: integer, min: 1, max: 1000000}
  step_control/feet_rate: {type: number, min: 0.1, max: 1000}
  step_control/start_tolerance: {type: number, min: -1, max: 10}
  step_control/start_yaw_tolerance: {type: number, min: -1, max: 3.15}
  step_control/landing_tolerance: {type: numbers, items: 3, min: 0, max: 1}
  step_control/max_hold: {type: number, exclusive_min: 0, max: 3600}
  step_control/map_check: {type: boolean}
  step_control/map_check_timeout: {type: number, exclusive_min: 0, max: 60}
  step_control/map_check_lag: {type: number, min: 0, max: 5}
  step_control/max_adjustment: {type: number, min: 0, max: 0.1}
  step_control/max_adjustment_yaw: {type: number, min: 0, max: 0.5}
  stitching/check_reachability: {type: boolean}
  reachability_polygon/tolerance: {type: number, min: 0, max: 0.2}
  terrain/resolution: {type: number, min: 0.005, max: 1}
  terrain/tile_size: {type: integer, min: 8, max: 1024}
  terrain/max_points: {type: integer, min: 1, max: 50000000}
  terrain/queue_size: {type: integer, min: 1, max: 1000}
  terrain/heartbeat: {type: number, exclusive_min: 0, max: 3600}
  terrain/map/x_range: {type: numbers, items: 2, min: -1000000, max: 1000000}
  terrain/map/y_range: {type: numbers, items: 2, min: -1000000, max: 1000000}
  terrain/map/mode: {type: string, enum: [rolling, fixed]}
  terrain/map/size: {type: numbers, items: 2, exclusive_min: 0, max: 1000}
  terrain/map/recenter: {type: number, min: 0, max: 1000}
  terrain/roi/radius: {type: number, exclusive_min: 0, max: 100}
  terrain/roi/lateral: {type: number, exclusive_min: 0, max: 100}
  terrain/roi/forward_offset: {type: number, min: -100, max: 100}
  terrain/roi/z_min: {type: number, min: -100, max: 100}
  terrain/roi/z_max: {type: number, min: -100, max: 100}
  terrain/roi/max_range: {type: number, exclusive_min: 0, max: 1000}
  terrain/voxel/leaf_z: {type: number, exclusive_min: 0, max: 1}
  terrain/outlier/cell_size: {type: number, exclusive_min: 0, max: 1}
  terrain/outlier/min_neighbors: {type: integer, min: 0, max: 26}
  terrain/fusion/band: {type: number, min: 0, max: 1}
  terrain/fusion/sensor_sigma: {type: number, exclusive_min: 0, max: 1}
  terrain/fusion/gate_sigma: {type: number, exclusive_min: 0, max: 100}
  terrain/fusion/gate_abs: {type: number, min: 0, max: 1}
  terrain/fusion/min_variance: {type: number, min: 0, max: 1}
  terrain/fusion/clear_after: {type: integer, min: 1, max: 1000}
  terrain/normals/radius: {type: number, exclusive_min: 0, max: 1}
  terrain/normals/min_cells: {type: integer, min: 3, max: 10000}
  terrain/normals/edge_band: {type: number, min: 0, max: 1}
  terrain/normals/edge_rms: {type: number, min: 0, max: 1}
  terrain/normals/noise: {type: number, min: 0, max: 0.1}
  terrain/normals/min_spread: {type: number, exclusive_min: 0, max: 1}
  terrain/normals/kink: {type: number, min: 1, max: 100}
  terrain/normals/agree: {type: number, min: 1, max: 100}
  terrain/save_period: {type: number, exclusive_min: 0, max: 3600}
  terrain/resume_window: {type: number, min: 0, max: 31536000}
  terrain/roi/min_range: {type: number, min: 0, max: 100}
  terrain/support/radius: {type: number, min: 0, max: 1}
  terrain/support/dz: {type: number, min: 0, max: 1}
  terrain/support/min_support: {type: integer, min: 0, max: 1000}
  terrain/support/wall_band: {type: number, exclusive_min: 0, max: 1}
  terrain/support/wall_fraction: {type: number, min: 0, max: 1}
  terrain/support/wall_cut: {type: number, min: -10, max: 10}
  terrain/veil/jump: {type: number, min: 0, max: 1}
  terrain/veil/eps: {type: number, min: 0, max: 1}
  terrain/veil/footprint: {type: number, min: 0, max: 0.5}
  terrain/veil/max_walk: {type: number, min: 0, max: 20}
  terrain/fusion/confirm_weight: {type: number, min: 0, max: 1000}
  terrain/fusion/confirm_new: {type: number, min: 0, max: 1000}
  terrain/fusion/normal_trigger: {type: number, min: 0, max: 1}
  terrain/rerun/color: {type: string}
  terrain/rerun/z_range: {type: numbers, items: 2, min: -1000, max: 1000}
  terrain/rerun/mesh_spacing: {type: number, exclusive_min: 0, max: 1}
  terrain/rerun/bytes_per_s: {type: number, exclusive_min: 0, max: 1.0e9}
  terrain/rerun/normals: {type: boolean}
  terrain/sim/artefacts: {type: number, min: 0, max: 0.5}
  terrain/sim/sensors: {type: strings}
  terrain/sim/revolutions: {type: integer, min: 1, max: 100}
  terrain/sim/noise_scale: {type: number, min: 0, max: 10}
