"""Verdicts in the robot's own limits: whether a plan to a goal would pass the goal checks, and why a plan failed."""
