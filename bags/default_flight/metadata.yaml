rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 207286416943
  starting_time:
    nanoseconds_since_epoch: 0
  message_count: 20832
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
      message_count: 10369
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
        type_description_hash: RIHS01_c5642cf3b76c11090243adfd52ac4eb5795d159368dde11ea9648185284c1902
      message_count: 10369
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
        type_description_hash: RIHS01_3acb25738873db10c8d897b8990efa7f528e284ffbeeadbe74e2bb6094a0bbb0
      message_count: 53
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
        type_description_hash: RIHS01_eb0fedab01a492d555882fe935c4ee5363bd35f469562daa332b95da9f833f14
      message_count: 1
    - topic_metadata:
        name: /nrv/heartbeat/design
        type: std_msgs/msg/Header
        serialization_format: cdr
        offered_qos_profiles:
          - history: keep_last
            depth: 0
            reliability: best_effort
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
        type_description_hash: RIHS01_f49fb3ae2cf070f793645ff749683ac6b06203e41c891e17701b1cb597ce6a01
      message_count: 10
    - topic_metadata:
        name: /nrv/heartbeat/sim
        type: std_msgs/msg/Header
        serialization_format: cdr
        offered_qos_profiles:
          - history: keep_last
            depth: 0
            reliability: best_effort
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
        type_description_hash: RIHS01_f49fb3ae2cf070f793645ff749683ac6b06203e41c891e17701b1cb597ce6a01
      message_count: 8
    - topic_metadata:
        name: /nrv/heartbeat/timers
        type: std_msgs/msg/Header
        serialization_format: cdr
        offered_qos_profiles:
          - history: keep_last
            depth: 0
            reliability: best_effort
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
        type_description_hash: RIHS01_f49fb3ae2cf070f793645ff749683ac6b06203e41c891e17701b1cb597ce6a01
      message_count: 9
  compression_format: ""
  compression_mode: ""
  relative_file_paths:
    - default_flight_0.mcap
  files:
    - path: default_flight_0.mcap
      starting_time:
        nanoseconds_since_epoch: 0
      duration:
        nanoseconds: 207286416943
      message_count: 20832
  custom_data:
    run_name: default_flight
    code_version: "0149c37f6143"
    data_hash: d4e29265ed7d79a6269ea92bb90cc78eef8a20f8c22e28a6734810a0aed61d34
  ros_distro: jazzy
