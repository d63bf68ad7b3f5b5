rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    zupt_import.dropped_duplicates: '0'
    zupt_import.name: imuMeasRight
    zupt_import.source: imuMeasRight.csv
  duration:
    nanoseconds: 120000000000
  files:
  - duration:
      nanoseconds: 120000000000
    message_count: 7201
    path: imuMeasRight_bag.mcap
    starting_time:
      nanoseconds_since_epoch: 1746921600000000000
  message_count: 7201
  relative_file_paths:
  - imuMeasRight_bag.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1746921600000000000
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 7201
    topic_metadata:
      name: /imu/data_raw
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/Imu
      type_description_hash: 
        RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b
  version: 9
