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
min_grip_force: 0.0  # no least force published (the hand takes any force up to 70 N)
max_grip_force: 70.0
# Grasp execution (see README, "Grasps a robot can execute"): grip_force is the force per finger
# the robot closes with (Franka Hand: continuous force up to 70 N; 20 N (assumed: a gentle
# household grasp)); pregrasp_clearance (assumed: no datasheet gives it) is the extra opening per
# side on the approach; support_clearance (assumed) the least distance of the gripper above the
# support plane.
grip_force: 20.0
pregrasp_clearance: 0.005
support_clearance: 0.005
# End effector for MoveIt (moveit_msgs/Grasp): from franka_description (github.com/frankaemika/
# franka_description, end_effectors/common/franka_hand.xacro, commit b299b39): the hand_tcp
# joint puts the TCP 0.1034 m along +z of the hand link, unrotated (the rubber fingertips'
# centres are at 0.0584 + 0.04525 = 0.10365 m); finger_joint1 and finger_joint2 are prismatic
# along +y and -y of the hand, 0 .. 0.04 m each, joint2 mimics joint1, and the pads touch at 0:
# each is half the width. The hand's y is the closing axis, z the approach, as the gripper
# frame's. Links and joints are prefixed with the arm id: panda_ here (fr3_ for an FR3); a
# MoveIt config whose end effector's parent_link is panda_link8 needs tcp_to_parent
# [0, 0, 0.1034, 0, 0, -0.3826834, 0.9238795] (the hand is turned -45 deg about z on link8).
end_effector:
  parent_link: panda_hand
  tcp_to_parent:
    translation: [0.0, 0.0, 0.1034]
    quaternion: [0.0, 0.0, 0.0, 1.0]
  finger_joints: [panda_finger_joint1, panda_finger_joint2]
  joint_offsets: [0.0, 0.0]  # m at width 0
  joint_scales: [0.5, 0.5]  # m per m of width
  assumed: []
