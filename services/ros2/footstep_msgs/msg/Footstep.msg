# One footstep of a plan: which foot, where it lands, and how the planner rated it.
uint8 LEFT=0
uint8 RIGHT=1

uint32 index                 # step index in the plan (0 and 1 are the start feet)
uint8 leg                    # LEFT or RIGHT
geometry_msgs/Pose pose      # sole centre on the ground, in the plan's frame
float64 swing_height         # m
float64 step_duration        # s
float64 cost
float64 risk                 # 0 (safe) to 1
bool valid
