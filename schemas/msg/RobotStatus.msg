# What the robot agent is doing, published on legnav/<robot>/status after every
# command it handles and at a fixed rate. Counters only grow during a session.
uint8 REASON_NONE=0           # moving, or never moved
uint8 REASON_DONE=1           # the action's period ended
uint8 REASON_TIMEOUT=2        # commands stopped while moving
uint8 REASON_CONTROLLER_LOST=3 # the commanding controller's liveliness went away
uint8 REASON_MALFORMED=4      # a payload on the command key did not decode
uint8 REASON_COMMANDED=5      # a STAY command
uint8 REASON_SHUTDOWN=6       # the agent is closing

std_msgs/Header header
string controller             # id of the controller whose command ran last
uint32 last_sequence          # sequence (NavAction.step) of the last executed command
uint8 last_action           # the action now running (STAY once stopped)
uint8 last_source           # TELEOP or POLICY: who sent the last executed command
bool moving
bool blocked                  # the last move was blocked (collision)
uint8 stop_reason
uint32 executed               # commands executed
uint32 rejected_stale         # too old (or from the future)
uint32 rejected_sequence      # sequence not above the last one of that controller session
uint32 rejected_controller    # controller not in the robot's allow list
uint32 malformed              # undecodable or out-of-range payloads
uint32 rejected_no_token      # the session that sent it holds no controller/<id>/<session> token (protocol 2;
                              # a protocol-1 controller declares controller/<id> and lands here)
