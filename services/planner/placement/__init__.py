"""3D placement: the per-(cell, yaw bin) placement store, its compiled look-ups, start and goal feet."""
