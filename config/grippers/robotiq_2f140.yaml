# Robotiq 2F-140 adaptive gripper in parallel (fingertip) grasping mode, standard pads.
# All values SI (metres, Pa/m, newtons).
# Published (Robotiq 2F-85/2F-140 instruction manual, specifications): stroke 0-140 mm; grip
# force 10-125 N.
# Approximate, read off the manual's drawings: fingertip pad 27 mm wide; fingers reach about
# 90 mm beyond the housing; housing about 210 mm along the closing axis when open, 75 mm across.
# Assumptions (not published): pad length 40 mm, finger thickness 17 mm and width 32 mm, palm
# thickness 60 mm; friction 0.5 (silicone pad on plastic, conservative); pad stiffness
# 2.5e8 Pa/m = Winkler modulus E / h of a 4 mm layer with E = 1 MPa; indentation 2 mm as in the
# paper.
name: robotiq_2f140
min_opening: 0.0
max_opening: 0.140
pad_width: 0.027
pad_length: 0.040
finger_depth: 0.090
finger_thickness: 0.017
finger_width: 0.032
palm_width: 0.210
palm_depth: 0.075
palm_thickness: 0.060
friction_coefficient: 0.5
indentation_depth: 0.002
pad_stiffness: 2.5e+8
max_grip_force: 125.0
