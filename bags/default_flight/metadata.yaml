rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 207355051707
  starting_time:
    nanoseconds_since_epoch: 0
  message_count: 20772
  topics_with_message_count:
    - topic_metadata:
        name: /clock
        type: rosgraph_msgs/msg/Clock
        serialization_format: cdr
        offered_qos_profiles:
          - history: keep_all
            depth: 0
            reliability: reliable
            durability: volatile
            deadline:
              sec: 9223372036
              nsec: 854775807
            lifespan:
              sec: 9223372036
              nsec: 854775807
            liveliness: automatic
            liveliness_lease_duration:
              sec: 9223372036
              nsec: 854775807
            avoid_ros_namespace_conventions: false
        type_description_hash: RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564
      message_count: 10377
    - topic_metadata:
        name: /nrv/vehicle_state
        type: nrv_msgs/msg/VehicleState
        serialization_format: cdr
        offered_qos_profiles:
          - history: keep_all
            depth: 0
            reliability: reliable
            durability: volatile
            deadline:
              sec: 9223372036
              nsec: 854775807
            lifespan:
              sec: 9223372036
              nsec: 854775807
            liveliness: automatic
            liveliness_lease_duration:
              sec: 9223372036
              nsec: 854775807
            avoid_ros_namespace_conventions: false
        type_description_hash: RIHS01_37d7c55047b8ea231dab00052ddd040f050a19ca97386da4aad31e95888aaa93
      message_count: 10377
    - topic_metadata:
        name: /nrv/flight_event
        type: nrv_msgs/msg/FlightEvent
        serialization_format: cdr
        offered_qos_profiles:
          - history: keep_last
            depth: 100
            reliability: reliable
            durability: transient_local
            deadline:
              sec: 9223372036
              nsec: 854775807
            lifespan:
              sec: 9223372036
              nsec: 854775807
            liveliness: automatic
            liveliness_lease_duration:
              sec: 9223372036
              nsec: 854775807
            avoid_ros_namespace_conventions: false
        type_description_hash: RIHS01_0741cde6c9dca16f0442f7212c39a3de60b6addb1f60bbbacce887aad4b38976
      message_count: 10
    - topic_metadata:
        name: /nrv/flight_summary
        type: nrv_msgs/msg/FlightSummary
        serialization_format: cdr
        offered_qos_profiles:
          - history: keep_last
            depth: 1
            reliability: reliable
            durability: transient_local
            deadline:
              sec: 9223372036
              nsec: 854775807
            lifespan:
              sec: 9223372036
              nsec: 854775807
            liveliness: automatic
            liveliness_lease_duration:
              sec: 9223372036
              nsec: 854775807
            avoid_ros_namespace_conventions: false
        type_description_hash: RIHS01_c5263bb0d43c7a24b848362a897f7bdf22477cdd41a141166d52385b402688f1
      message_count: 1
    - topic_metadata:
        name: /nrv/timer_status
        type: nrv_msgs/msg/TimerStatus
        serialization_format: cdr
        offered_qos_profiles:
          - history: keep_last
            depth: 1
            reliability: reliable
            durability: transient_local
            deadline:
              sec: 9223372036
              nsec: 854775807
            lifespan:
              sec: 9223372036
              nsec: 854775807
            liveliness: automatic
            liveliness_lease_duration:
              sec: 9223372036
              nsec: 854775807
            avoid_ros_namespace_conventions: false
        type_description_hash: RIHS01_ca461d0556833853d4c9b18da42a6058a4ade02a6c55a92d787eaed9547e2f6d
      message_count: 4
    - topic_metadata:
        name: /nrv/timer_command
        type: nrv_msgs/msg/TimerCommand
        serialization_format: cdr
        offered_qos_profiles:
          - history: keep_last
            depth: 10
            reliability: reliable
            durability: transient_local
            deadline:
              sec: 9223372036
              nsec: 854775807
            lifespan:
              sec: 9223372036
              nsec: 854775807
            liveliness: automatic
            liveliness_lease_duration:
              sec: 9223372036
              nsec: 854775807
            avoid_ros_namespace_conventions: false
        type_description_hash: RIHS01_570b65e8819842de8e22edb6d292c3403877a1d7d998e284c4d898401fe17cc3
      message_count: 2
    - topic_metadata:
        name: /nrv/timer_settings
        type: nrv_msgs/msg/TimerSettings
        serialization_format: cdr
        offered_qos_profiles:
          - history: keep_last
            depth: 1
            reliability: reliable
            durability: transient_local
            deadline:
              sec: 9223372036
              nsec: 854775807
            lifespan:
              sec: 9223372036
              nsec: 854775807
            liveliness: automatic
            liveliness_lease_duration:
              sec: 9223372036
              nsec: 854775807
            avoid_ros_namespace_conventions: false
        type_description_hash: RIHS01_4f7b0b328604f8fcc191035748afcef54a31c9e8e0feceea477c3a5ff7a54e8a
      message_count: 1
  compression_format: ""
  compression_mode: ""
  relative_file_paths:
    - default_flight_0.mcap
  files:
    - path: default_flight_0.mcap
      starting_time:
        nanoseconds_since_epoch: 0
      duration:
        nanoseconds: 207355051707
      message_count: 20772
  custom_data:
    run_name: default_flight
    code_version: "6573bd9cd2be-dirty"
    data_hash: d4e29265ed7d79a6269ea92bb90cc78eef8a20f8c22e28a6734810a0aed61d34
  ros_distro: jazzy
