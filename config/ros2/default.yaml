# The ROS 2 gateway (footstep service ros2 / footstep up --ros2): who it is in the ROS graph and what it maps where.
ros2:
  distro: jazzy            # jazzy | kilted | humble (humble writes rmw_zenoh's TypeHashNotSupported placeholder)
  domain: 0                # ROS_DOMAIN_ID (--ros2-domain overrides)
  namespace: /             # the node's namespace; relative topic names below live in it
  node: footstep           # the node name `ros2 node list` shows
  enclave: /
  world_frame: world       # the only frame clouds and goals may be in; each pose of the plan is in it
  goal_action: walk        # a goal on the goal topic: walk (plan, then execute) or plan (publish the plan only)
  topics:
    points: /points                # sensor_msgs/PointCloud2 in -> terrain/points
    goal: /goal_pose               # geometry_msgs/PoseStamped in (RViz's "2D Goal Pose")
    path: footstep_plan            # nav_msgs/Path out: one pose per foot
    body_path: footstep_body_path  # nav_msgs/Path out: the latest body path, stance-centre poses (latched)
    markers: footstep_markers      # visualization_msgs/MarkerArray out: feet coloured by risk (latched)
    walk_state: footstep_walk_state  # std_msgs/String out: step_control feedback as JSON
  action: plan_footsteps   # footstep_msgs/action/PlanFootsteps
  navigate_action: navigate_to_pose   # nav2_msgs/action/NavigateToPose: walk to a pose, Nav2-style
  planning_time: 2.0       # s: the budget of a goal from the goal topic (and of an action goal that gives 0)
  sensor_height: 1.6       # m above the feet centre: PointCloud2 has no sensor origin, the terrain needs one
  foot_size: [0.26, 0.14, 0.02]   # m: the marker boxes
