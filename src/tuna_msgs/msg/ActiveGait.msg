# The gait the CPG runs, latched on active_gait and published whenever it changes: the cpg's
# initial parameters, an accepted gait_command, a parameter set (tuna gait, tuna heading,
# tuna teleop) or an entry of the run's schedule. header.stamp: the ROS time from which it
# applies. Units: SI and radians (REP-103).

std_msgs/Header header
float64 frequency        # Hz
float64 phase_lag        # rad, lag of each joint behind the previous one
float64[] amplitude      # rad, one per joint
float64[] offset         # rad, zero offset per joint (before the heading bias)
uint8 drive_mode         # GaitCommand.DRIVE_CRUISE | DRIVE_BURST
string heading_mode      # off | heading | yaw_rate
float64 heading_target   # rad, relative to the heading at the start (heading mode)
float64 yaw_rate_target  # rad/s (yaw_rate mode)
string source            # parameters | gait_command | set | schedule
uint32 schedule_entry    # 1-based entry of the schedule (source schedule), else 0
