# Default scene of slave_sim: one vertical wall in front of the PUMA 560.
#
# Frames and units: poses in `world` (= slave_base, DH frame 0 at the shoulder,
# z up, x forward), metres, radians; stiffness N/m, damping N s/m.
#
# Where the wall is: its touched face is the plane x = 0.55 m, facing the robot
# (normal -x), 1.2 m wide (y from -0.75 to 0.45) and 1.0 m tall (z from -0.4
# to 0.6). At the home pose (config/nodes/slave_sim.yaml home_q =
# [0, -55, 50, 0, -75, 0] deg) the tool tip slave_ee is at about
# (0.404, -0.150, 0.092) m pointing forward (+x, 10 deg up), so the tool
# touches the wall after about 0.146 m of motion along +x.
#
# Format (robo_teleop.core.planning.scene.scene_from_dict): optional `contact`
# defaults for every body, then lists `walls` (point on the touched face,
# outward normal, size [width, height], thickness behind the face), `boxes`
# (size [x, y, z] full edges, centre position, rpy = R = Rz(yaw) Ry(pitch) Rx(roll))
# and `spheres` (radius, position). Every body may set name, colour (RGBA in
# [0, 1]), stiffness, damping, friction.
name: default
description: a vertical wall at x = 0.55 m in front of the home pose
contact: {stiffness: 5000.0, damping: 50.0, friction: 0.5}
walls:
  - name: front_wall
    point: [0.55, -0.15, 0.1]
    normal: [-1.0, 0.0, 0.0]
    size: [1.2, 1.0]
    thickness: 0.02
    colour: [0.8, 0.35, 0.3, 0.6]
