"""A plain rclpy publisher at 200 Hz (wall time) for the recorder's crash test."""

import rclpy
from rclpy.node import Node
from std_msgs.msg import UInt64


def main() -> None:
    rclpy.init()
    node = Node('talker')
    pub = node.create_publisher(UInt64, '/tuna/test/counter', 10)
    count = [0]

    def tick() -> None:
        pub.publish(UInt64(data=count[0]))
        count[0] += 1

    node.create_timer(0.005, tick)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    rclpy.try_shutdown()


if __name__ == '__main__':
    main()
