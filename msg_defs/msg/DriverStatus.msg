# The driver's state and what the actuator reports.

uint8 STATE_IDLE = 0
uint8 STATE_ARMED = 1
uint8 STATE_EXECUTING = 2
uint8 STATE_PAUSED = 3
uint8 STATE_DONE = 4
uint8 STATE_FAULT = 5

std_msgs/Header header
uint8 state
uint32 plan_id
uint32 segment_index
float64 progress            # fraction of the plan's length inserted, 0..1
float64 commanded_depth     # m
float64 commanded_force     # N
float64 measured_depth      # m
float64 measured_force      # N
float64 measured_twist      # rad
uint8 fault_code            # 0 = none; else the actuator's or driver's fault code
string fault                # human-readable reason of the fault, empty when none
