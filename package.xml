<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>quadgrasp_ros</name>
  <version>0.1.0</version>
  <description>
    Parallel-gripper grasp planning on triangle meshes: quadric-surface decomposition, soft-finger
    contact model and Ferrari-Canny quality, served by the grasp_planner node (PlanGrasps service).
  </description>
  <maintainer email="quadgrasp@example.com">quadgrasp maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>quadgrasp_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>shape_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <!--
    Optional: the MoveIt interfaces (GraspPlanning action and service, docs/moveit.md). The
    node runs without them (it logs "MoveIt interfaces not offered" and serves PlanGrasps).
  -->
  <exec_depend>grasping_msgs</exec_depend>
  <exec_depend>moveit_msgs</exec_depend>

  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-rtree</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-trimesh-pip</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!--
    No rosdep key exists (ros/rosdistro rosdep/python.yaml) for python-fcl, embreex and
    manifold3d, and python3-numba resolves on Debian only: on a ROS install, take them from
    pip with the exact versions of requirements.txt
    (pip install python-fcl numba embreex manifold3d).
  -->

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-timeout</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
