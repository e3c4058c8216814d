"""robo_teleop: a ROS 2 Jazzy node graph for a teleoperated robot arm."""

__version__ = '0.1.0'
