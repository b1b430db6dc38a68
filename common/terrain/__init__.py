"""The terrain map shared by terrain service and planner: the elevation grid, batch lookups, the replica."""
