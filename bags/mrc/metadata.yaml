rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    surge_sil.controller: mrc
    surge_sil.controller_params: '{"law": "mrc", "zeta": 0.9, "wn": 5.5, "tau_f":
      0.1}'
    surge_sil.discretization: tustin
    surge_sil.dt: '0.005'
    surge_sil.mode: lockstep
    surge_sil.reference: '2.0'
    surge_sil.scenario: noise_wave
    surge_sil.seed: '0'
    surge_sil.version: 0.1.0
    surge_sil.window: '50.0'
  duration:
    nanoseconds: 50000000000
  files:
  - duration:
      nanoseconds: 50000000000
    message_count: 60006
    path: mrc.mcap
    starting_time:
      nanoseconds_since_epoch: 0
  message_count: 60006
  relative_file_paths:
  - mrc.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 0
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 10001
    topic_metadata:
      name: /surge/reference
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/TwistStamped
      type_description_hash: 
        RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64
  - message_count: 10001
    topic_metadata:
      name: /surge/true_speed
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/TwistStamped
      type_description_hash: 
        RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64
  - message_count: 10001
    topic_metadata:
      name: /surge/measured_speed
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/TwistStamped
      type_description_hash: 
        RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64
  - message_count: 10001
    topic_metadata:
      name: /surge/thrust_cmd
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/WrenchStamped
      type_description_hash: 
        RIHS01_8dc3deaf06b2ab281f9f9a742a8961c328ca7cec16e3fd6586d3a5c83fa78f77
  - message_count: 10001
    topic_metadata:
      name: /surge/disturbance
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/WrenchStamped
      type_description_hash: 
        RIHS01_8dc3deaf06b2ab281f9f9a742a8961c328ca7cec16e3fd6586d3a5c83fa78f77
  - message_count: 10001
    topic_metadata:
      name: /clock
      offered_qos_profiles: []
      serialization_format: cdr
      type: rosgraph_msgs/msg/Clock
      type_description_hash: 
        RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564
  version: 9
