# The ROS 2 gateway (footstep service ros2 / footstep up --ros2): who it is in the ROS graph and what it maps where.
ros2:
  distro: jazzy            # jazzy | kilted | humble (humble writes rmw_zenoh's TypeHashNotSupported placeholder)
  domain: 0                # ROS_DOMAIN_ID (--ros2-domain overrides)
  namespace: /             # the node's namespace; relative topic names below live in it
  node: footstep           # the node name `ros2 node list` shows
  enclave: /
  world_frame: world       # the map frame: clouds and goals are brought into it with TF, every pose the gateway
                           #   publishes is in it (a REP-105 tree's `map`: set `world_frame: map`)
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
  sensor_height: 1.6       # m above the feet centre: the sensor origin of a world-frame cloud when TF cannot say
  tf:
    enabled: true          # read /tf and /tf_static; false: clouds and goals must be in world_frame
    cache_s: 10.0          # s of dynamic transforms kept (tf2's default); an older cloud is refused
    wait_s: 0.2            # s a cloud or goal waits for the transform at its stamp before it is refused
    sensor_frame: ""       # a world-frame cloud's sensor origin: this frame's from TF ("": feet + sensor_height)
    publish:               # TF out: the robot's feet as REP-120 frames on /tf
      enabled: true
      parent: ""           # their parent frame ("": world_frame; or e.g. odom, through TF's world -> odom)
      left: l_sole
      right: r_sole
      stance: base_footprint
      rate: 10.0           # Hz, as step control sends robot/feet (and at once when a foot moved)
  foot_size: [0.26, 0.14, 0.02]   # m: the marker boxes
