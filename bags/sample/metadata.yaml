rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data: null
  duration:
    nanoseconds: 4500000000
  files:
  - duration:
      nanoseconds: 4500000000
    message_count: 546
    path: sample.mcap
    starting_time:
      nanoseconds_since_epoch: 1700000000000000000
  message_count: 546
  relative_file_paths:
  - sample.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1700000000000000000
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 1
    topic_metadata:
      name: /gt/terrain
      offered_qos_profiles: []
      serialization_format: cdr
      type: gm_msgs/msg/Terrain
      type_description_hash: 
        RIHS01_7a112a68a4f3c63661576b64008cf6d0dfd61f6f6681a92d6d70d67a38cb6605
  - message_count: 1
    topic_metadata:
      name: /gt/scene
      offered_qos_profiles: []
      serialization_format: cdr
      type: std_msgs/msg/String
      type_description_hash: 
        RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18
  - message_count: 136
    topic_metadata:
      name: /camera/image/compressed
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/CompressedImage
      type_description_hash: 
        RIHS01_15640771531571185e2efc8a100baf923961a4d15d5569652e6cb6691e8e371a
  - message_count: 136
    topic_metadata:
      name: /camera/camera_info
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/CameraInfo
      type_description_hash: 
        RIHS01_b3dfd68ff46c9d56c80fd3bd4ed22c7a4ddce8c8348f2f59c299e73118e7e275
  - message_count: 136
    topic_metadata:
      name: /gt/camera_pose
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/PoseStamped
      type_description_hash: 
        RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8
  - message_count: 136
    topic_metadata:
      name: /gt/body
      offered_qos_profiles: []
      serialization_format: cdr
      type: gm_msgs/msg/GroundTruthBody
      type_description_hash: 
        RIHS01_d010e815ded8eae6b4578d03b8890b89ec893a7dd6e39aa228fc670b35d74d12
  version: 9
