# Plugin sets of the step_control role: exactly one StepControllerPlugin (a singleton type) per set.
plugin_sets:
  step_control_sim:
    simulated_walking_controller:
      import: services.step_control.controller_plugins:SimulatedWalkingController
      params: {speed_factor: 1.0}
  step_control_bridge:
    zenoh_bridge_controller:
      import: services.step_control.controller_plugins:ZenohBridgeController
      params: {key_prefix: step_control/bridge, encoding: msgpack, time_factor: 1.0}
