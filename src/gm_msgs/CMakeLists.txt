cmake_minimum_required(VERSION 3.16)
project(gm_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)

set(msg_files
  "msg/Keypoints2D.msg"
  "msg/LocalPose3D.msg"
  "msg/CameraDelta.msg"
  "msg/CameraDeltaArray.msg"
  "msg/BiasTarget.msg"
  "msg/GlobalEstimate.msg"
  "msg/GroundTruthBody.msg"
  "msg/Terrain.msg"
  "msg/EvaluationReport.msg"
  "msg/FocalEstimate.msg"
  "msg/GroundPlane.msg"
)

rosidl_generate_interfaces(${PROJECT_NAME}
  ${msg_files}
  DEPENDENCIES builtin_interfaces std_msgs geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
