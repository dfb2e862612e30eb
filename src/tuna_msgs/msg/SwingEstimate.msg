# A joint controller's estimate of the measured swing, and its errors against the command.

std_msgs/Header header
uint8 joint_index
string estimator         # 'paper' (FFT of 1024 samples) or 'fast'
float64 frequency        # Hz
float64 amplitude        # rad
float64 offset           # rad
float64 phase            # rad, measured swing phase relative to this joint's reference
float64 amplitude_error  # rad, commanded - measured
float64 offset_error     # rad, commanded - measured
float64 phase_error      # rad, wrapped to [-pi, pi)
bool valid               # an estimate exists
bool converged           # the estimate has settled
