# The default wall plus a box and a sphere to touch beside the home pose.
# Frames and units as in default.yaml (world = slave_base, m, rad, N/m, N s/m).
name: objects
description: the front wall, a stiff box on the right and a soft sphere on the left
contact: {stiffness: 5000.0, damping: 50.0, friction: 0.5}
walls:
  - name: front_wall
    point: [0.55, -0.15, 0.1]
    normal: [-1.0, 0.0, 0.0]
    size: [1.2, 1.0]
boxes:
  - name: block
    size: [0.1, 0.1, 0.1]
    position: [0.40, -0.40, 0.0]
    stiffness: 20000.0
spheres:
  - name: ball
    radius: 0.06
    position: [0.40, 0.10, 0.05]
    stiffness: 1000.0
    damping: 20.0
