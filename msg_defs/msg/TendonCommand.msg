# One command as the driver sent it to the actuator, decoded.

uint8 MODE_IDLE = 0         # no motion, zero force
uint8 MODE_INSERT = 1       # advance to insertion_depth with tendon_force and twist
uint8 MODE_HOLD = 2         # hold depth, keep force (paused)
uint8 MODE_SAFE_STOP = 3    # zero force, insertion stopped (fault or emergency stop)

std_msgs/Header header
uint32 plan_id
uint32 segment_index
uint8 mode
float64 insertion_depth     # commanded insertion depth along the path (m)
float64 tendon_force        # N; the sign picks the tendon side (positive bends toward +y)
float64 twist               # commanded ribbon twist about the tangent (rad)
uint8 counter               # alive counter of the CAN frame that carried this command
