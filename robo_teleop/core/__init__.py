"""Pure numpy robotics: no rclpy, no pybullet, no matplotlib below here.

One concept per module, named for what it is (DESIGN.md section 3).
"""
