"""Walking logic shared by planner and step controller: the step queue and plan stitching."""
