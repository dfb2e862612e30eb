# The CPG's reference for one joint at one instant, and the swing it was made from.

std_msgs/Header header   # stamp: the ROS time of the step this reference belongs to
uint8 joint_index        # 1 .. n, from the head backwards
float64 angle            # rad, reference joint angle
float64 velocity         # rad/s, its time derivative
float64 frequency        # Hz, oscillator frequency
float64 amplitude        # rad, oscillator amplitude
float64 offset           # rad, oscillator zero offset
float64 phase            # rad, oscillator phase in [-pi, pi)
float64 phase_lag        # rad, commanded lag behind the previous joint
uint8 drive_mode         # GaitCommand.DRIVE_*
