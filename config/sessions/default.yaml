# Default scripted operator session (about 23 s), read by
# robo_teleop.config.device.load_session -> core.virtual_hand.OperatorSession.
#
# Positions are targets for the operator's hand, in metres in master_base
# (the master's own space: the slave's scale mu is applied by the controller).
# Home is the device's home handle point (config/devices/touch.yaml):
# (0.1881, 0.0, 0.130); the workspace is 70 (x) x 160 (y) x 120 (z) mm around it.
# Hand speeds are about 0.1 m/s (the linear moves exactly, the minimum-jerk
# moves at their peak).
#
# Segments: move {to, duration [s], profile: linear | minimum_jerk},
# hold {duration}, clutch {action: press | release},
# button {name: button_1 | button_2, action}.

description: >-
  Start at home; a 100 x 80 mm rectangle in the y-z plane at 0.1 m/s; back home;
  25 mm forward; clutch, reposition 50 mm back, release; then a slow push in +x
  (towards the wall of the default scene: the slave continues from where the
  clutch held it), a hold against it, and back home.

hand:                          # the operator's hand on the handle
  stiffness: 300.0             # [N/m]
  damping: 3.0                 # [N s/m]
  rotational_stiffness: 0.02   # [N m/rad], holds the stylus orientation
  rotational_damping: 5.0e-4   # [N m s/rad]

start: [0.1881, 0.0, 0.130]

segments:
  - {type: hold, duration: 1.5}
  # rectangle in the y-z plane
  - {type: move, to: [0.1881, 0.050, 0.130], duration: 0.9, profile: minimum_jerk}
  - {type: move, to: [0.1881, 0.050, 0.170], duration: 0.4, profile: linear}
  - {type: move, to: [0.1881, -0.050, 0.170], duration: 1.0, profile: linear}
  - {type: move, to: [0.1881, -0.050, 0.090], duration: 0.8, profile: linear}
  - {type: move, to: [0.1881, 0.050, 0.090], duration: 1.0, profile: linear}
  - {type: move, to: [0.1881, 0.000, 0.130], duration: 1.2, profile: minimum_jerk}
  - {type: hold, duration: 1.0}
  # forward, then clutch and reposition the hand back
  - {type: move, to: [0.2131, 0.000, 0.130], duration: 0.5, profile: minimum_jerk}
  - {type: hold, duration: 0.5}
  - {type: clutch, action: press}
  - {type: hold, duration: 0.3}
  - {type: move, to: [0.1631, 0.000, 0.130], duration: 1.0, profile: minimum_jerk}
  - {type: hold, duration: 0.3}
  - {type: clutch, action: release}
  - {type: hold, duration: 1.0}
  # slow push in +x into the wall (8.3 mm/s): at mu = 2 the slave target ends
  # about 24 mm behind the default wall's face; hold against it, back home
  - {type: move, to: [0.2230, 0.000, 0.130], duration: 7.2, profile: linear}
  - {type: hold, duration: 2.0}
  - {type: move, to: [0.1881, 0.000, 0.130], duration: 1.0, profile: minimum_jerk}
  - {type: hold, duration: 2.5}
