"""The applications: the footstep CLI, the launcher, the demo."""
