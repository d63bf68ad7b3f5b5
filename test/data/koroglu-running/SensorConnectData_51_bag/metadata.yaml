rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    zupt_import.dropped_duplicates: '0'
    zupt_import.name: SensorConnectData_51_GDLBIO
    zupt_import.source: SensorConnectData_51_GDLBIO.mat
  duration:
    nanoseconds: 38494605065
  files:
  - duration:
      nanoseconds: 38494605065
    message_count: 7700
    path: SensorConnectData_51_bag.mcap
    starting_time:
      nanoseconds_since_epoch: 1757203200000000000
  message_count: 7700
  relative_file_paths:
  - SensorConnectData_51_bag.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1757203200000000000
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 7700
    topic_metadata:
      name: /imu/data_raw
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/Imu
      type_description_hash: 
        RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b
  version: 9
