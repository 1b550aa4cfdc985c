# Franka Emika Hand (Panda / FR3 gripper), standard fingers.
# All values SI (metres, Pa/m, newtons).
# Published (Franka datasheet): stroke 0-80 mm (2 x 40 mm); continuous grasping force 70 N
# (140 N maximum for a short time).
# From the collision geometry of franka_description (hand.urdf, approximate): rubber fingertip
# 17.5 mm wide (x) by 18.5 mm long (z) by 15.2 mm thick (y); fingers reach about 54 mm below the
# hand body; hand body about 204 mm along the closing axis by 63 mm across by 58 mm high.
# Assumptions (not published): friction 0.5 (rubber on plastic, conservative); pad stiffness
# 2.5e8 Pa/m = Winkler modulus E / h of a 4 mm rubber layer with E = 1 MPa; indentation 2 mm as
# in the paper.
name: franka_hand
min_opening: 0.0
max_opening: 0.080
pad_width: 0.0175
pad_length: 0.0185
finger_depth: 0.054
finger_thickness: 0.0152
finger_width: 0.022
palm_width: 0.204
palm_depth: 0.063
palm_thickness: 0.058
friction_coefficient: 0.5
indentation_depth: 0.002
pad_stiffness: 2.5e+8
max_grip_force: 70.0
