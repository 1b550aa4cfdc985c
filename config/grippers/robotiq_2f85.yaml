# Robotiq 2F-85 adaptive gripper in parallel (fingertip) grasping mode, standard pads.
# All values SI (metres, Pa/m, newtons).
# Published (Robotiq 2F-85/2F-140 instruction manual, specifications): stroke 0-85 mm; grip
# force 20-235 N.
# Approximate, read off the manual's drawings: fingertip pad 22 mm wide; fingers reach about
# 60 mm beyond the housing; housing about 150 mm along the closing axis when open, 75 mm across.
# Assumptions (not published): pad length 35 mm, finger thickness 15 mm and width 27 mm, palm
# thickness 60 mm; friction 0.5 (silicone pad on plastic, conservative); pad stiffness
# 2.5e8 Pa/m = Winkler modulus E / h of a 4 mm layer with E = 1 MPa; indentation 2 mm as in the
# paper.
name: robotiq_2f85
min_opening: 0.0
max_opening: 0.085
pad_width: 0.022
pad_length: 0.035
finger_depth: 0.060
finger_thickness: 0.015
finger_width: 0.027
palm_width: 0.150
palm_depth: 0.075
palm_thickness: 0.060
friction_coefficient: 0.5
indentation_depth: 0.002
pad_stiffness: 2.5e+8
max_grip_force: 235.0
