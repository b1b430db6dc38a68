"""The ROS 2 gateway over rmw_zenoh: wire format, types, translation and the Zenoh shell."""
