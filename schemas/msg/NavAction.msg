# The discrete action taken from step `step` (or a label for it, in a
# <log>.labels.mcap sidecar).
uint8 FORWARD=0
uint8 BACKWARD=1
uint8 LEFT=2
uint8 RIGHT=3
uint8 STAY=4
uint8 NONE=255        # retracts an earlier label of the same source (GUI undo)

uint8 EXPERT=0
uint8 TELEOP=1
uint8 POLICY=2
uint8 GUI=3
uint8 IDM=4
uint8 FLOW=5

std_msgs/Header header
uint32 step
uint8 action
uint8 source
float32 confidence    # 1.0 for EXPERT/TELEOP/GUI; a probability for IDM/FLOW/POLICY
bool blocked          # the move was attempted but blocked (collision); the state stayed
