# The drive of one electromagnetic joint: signed coil voltage from its H-bridge.

std_msgs/Header header   # stamp: the step of the joint state this command answers
uint8 joint_index
float64 voltage          # V, signed; |voltage| <= bus voltage
uint8 drive_mode         # GaitCommand.DRIVE_*
bool enable              # false: coils off (H-bridge disabled)
