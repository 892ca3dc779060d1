<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>gm_odometry</name>
  <version>0.1.0</version>
  <description>Visual odometry node: SIFT matching, biased normalised eight-point RANSAC, model selection (fundamental / homography / static).</description>
  <maintainer email="maintainers@gm-project.org">gm maintainers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>gm_msgs</exec_depend>
  <exec_depend>gm_detect</exec_depend>
  <exec_depend>gm_estimator</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export><build_type>ament_python</build_type></export>
</package>
