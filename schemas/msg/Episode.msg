# One navigation episode: written when it starts (outcome RUNNING) and again
# when it ends (SUCCESS, FAILURE or ABORTED).
uint8 RUNNING=0
uint8 SUCCESS=1
uint8 FAILURE=2
uint8 ABORTED=3

std_msgs/Header header
uint32 index
geometry_msgs/Pose2D start          # lattice state (x, y in m, theta in rad)
geometry_msgs/Pose2D goal
string goal_camera                  # the camera (perspective) the goal image is taken from
uint32 optimal_distance             # shortest-path length in steps, 0 if unknown
uint32 step_limit                   # 0 if unlimited
uint32 steps_taken
uint8 outcome
