# A gait for the CPG. Joint i+1 lags joint i by phase_lag:
#   theta_i(t) = offset_i + amplitude_i * sin(2 pi frequency t - (i - 1) phase_lag)
# Units: SI and radians (REP-103).

uint8 DRIVE_CRUISE=0  # mode one: one coil per joint at a time (efficient)
uint8 DRIVE_BURST=1   # mode two: both coils carry the current (more torque)

std_msgs/Header header
float64 frequency        # Hz, 0 .. 8
float64 phase_lag        # rad, lag of each joint behind the previous one, 0 .. pi
float64[] amplitude      # rad, one per joint
float64[] offset         # rad, zero offset (mean angle) per joint
uint8 drive_mode
