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
min_grip_force: 20.0  # the published range 20-235 N: its least setting
max_grip_force: 235.0
# Grasp execution (see README, "Grasps a robot can execute"): grip_force is the force per finger
# the robot closes with (Robotiq 2F-85: grip force 20-235 N (published); 20 N, its smallest
# setting); pregrasp_clearance (assumed: no datasheet gives it) is the extra opening per side on
# the approach; support_clearance (assumed) the least distance of the gripper above the support
# plane.
grip_force: 20.0
pregrasp_clearance: 0.005
support_clearance: 0.005
# End effector for MoveIt (moveit_msgs/Grasp): from the 2F-85 URDF of ros2_robotiq_gripper
# (github.com/PickNikRobotics/ros2_robotiq_gripper, robotiq_description/urdf/
# robotiq_2f_85_macro.urdf.xacro and the collision meshes, commit 3b6cf8f): fingers close along
# x of robotiq_85_base_link, approach +z; the one actuated joint robotiq_85_left_knuckle_joint
# runs 0 (open) .. 0.8 rad (closed), the others mimic it. Forward kinematics of that URDF to
# the inner faces of the fingertips: 0.0850 m apart at 0 rad, 0.0002 m at 0.8 rad (the
# published stroke 0-85 mm); the pad centres lie 0.130 m (open) .. 0.144 m (closed) along z.
# The gripper frame's y is the base link's x: a quarter turn about z (-90 deg; +90 deg is the
# same grasp of the symmetric gripper).
end_effector:
  parent_link: robotiq_85_base_link
  tcp_to_parent:
    translation: [0.0, 0.0, 0.137]
    quaternion: [0.0, 0.0, -0.7071067811865476, 0.7071067811865476]
  finger_joints: [robotiq_85_left_knuckle_joint]
  joint_offsets: [0.8]  # rad at width 0
  joint_scales: [-9.411764705882353]  # rad per m of width: -0.8 / 0.085
  assumed:
    - 'tcp z 0.137 m: the middle of the pad centres'' travel 0.130-0.144 m over the stroke
      (a fixed TCP is up to 7 mm off along the approach)'
    - 'linear width map: the linkage gives 0.045 m at 0.4 rad where the line gives 0.0425 m
      (up to 3 mm, 0.03 rad)'
    - 'parent link robotiq_85_base_link: a robot with a coupling or adapter between flange and
      gripper adds its transform'
