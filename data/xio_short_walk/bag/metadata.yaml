rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    zupt_import.dropped_duplicates: '205'
    zupt_import.name: short_walk
    zupt_import.source: short_walk.csv
  duration:
    nanoseconds: 41618029590
  files:
  - duration:
      nanoseconds: 41618029590
    message_count: 16334
    path: bag.mcap
    starting_time:
      nanoseconds_since_epoch: 1695600000000000000
  message_count: 16334
  relative_file_paths:
  - bag.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1695600000000000000
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 16334
    topic_metadata:
      name: /imu/data_raw
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/Imu
      type_description_hash: 
        RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b
  version: 9
