cmake_minimum_required(VERSION 3.8)
project(eventpoint_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/Keypoint.msg"
  "msg/TrackPoint.msg"
  "msg/Descriptors.msg"
  "msg/Features.msg"
  "msg/FrameRef.msg"
  "msg/Match.msg"
  "msg/MatchSet.msg"
  "msg/Matches.msg"
  "msg/HomographyEstimate.msg"
  "msg/Homography.msg"
  "msg/Health.msg"
  DEPENDENCIES std_msgs
)

ament_package()
