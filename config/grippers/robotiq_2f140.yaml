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
min_grip_force: 10.0  # the published range 10-125 N: its least setting
max_grip_force: 125.0
# Grasp execution (see README, "Grasps a robot can execute"): grip_force is the force per finger
# the robot closes with (Robotiq 2F-140: grip force 10-125 N (published); 10 N, its smallest
# setting); pregrasp_clearance (assumed: no datasheet gives it) is the extra opening per side on
# the approach; support_clearance (assumed) the least distance of the gripper above the support
# plane.
grip_force: 10.0
pregrasp_clearance: 0.005
support_clearance: 0.005
# End effector for MoveIt (moveit_msgs/Grasp): from the 2F-140 URDF of ros2_robotiq_gripper
# (github.com/PickNikRobotics/ros2_robotiq_gripper, robotiq_description/urdf/
# robotiq_2f_140.xacro and robotiq_2f_140_macro.urdf.xacro, commit 3b6cf8f): fingers close along
# y of robotiq_140_base_link, approach +z; the actuated joint finger_joint runs 0 (open) ..
# 0.7 rad (closed; the driver's closed position is 0.695), the others mimic it. Forward
# kinematics to the inner faces of the inner_finger_pad boxes: 0.1286 m apart at 0 rad, 0.0 m
# at 0.7 rad; the pad centres lie 0.177 m (open) .. 0.201 m (closed) along z. The gripper frame
# is the base link's own orientation (pads along y).
end_effector:
  parent_link: robotiq_140_base_link
  tcp_to_parent:
    translation: [0.0, 0.0, 0.189]
    quaternion: [0.0, 0.0, 0.0, 1.0]
  finger_joints: [finger_joint]
  joint_offsets: [0.7]  # rad at width 0
  joint_scales: [-5.0]  # rad per m of width: -0.7 / 0.140
  assumed:
    - 'width map through the published stroke 0.140 m at 0 rad: the URDF pads are 0.1286 m
      apart there'
    - 'tcp z 0.189 m: the middle of the pad centres'' travel 0.177-0.201 m over the stroke
      (a fixed TCP is up to 12 mm off along the approach)'
    - 'parent link robotiq_140_base_link: the macro''s robotiq_base_link is a quarter turn
      about z plus the mount origin away'
