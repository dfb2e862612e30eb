"""The QoS profiles of the tuna graph, one per kind of data, named once.

Lockstep simulation needs every sample of the control loop (a lost joint state would stall the
step), so streams are reliable with a short history rather than best-effort sensor QoS.
"""

from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile,
                       ReliabilityPolicy)

# Periodic control-loop data: joint states, references, coil commands, IMU, odometry, /clock.
STREAM = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50,
                    reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.VOLATILE)

# Commands whose latest value matters to late joiners: the gait command.
LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                     reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)

# Slow status: swing estimates, /diagnostics.
STATUS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=20,
                    reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.VOLATILE)

# Transforms, as tf2_ros's broadcasters offer them: /tf reliable, volatile, keep last 100;
# /tf_static (and robot_description, as robot_state_publisher offers it) latched.
TF = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                reliability=ReliabilityPolicy.RELIABLE,
                durability=DurabilityPolicy.VOLATILE)
TF_STATIC = LATCHED
