"""The footstep planner library: plugin types, default plugins, ARA* search, 3D placement and the Planner facade."""
