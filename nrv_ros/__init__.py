"""The ROS layer shared by every node of the project (floor 1).

``nrv_ros.common``: the ROS 2 contract (topic and service names, QoS profiles, sim-time stamps),
process start-up of a node, heartbeats, the project environment; ``nrv_ros.topics``: the topic
table as data (types, QoS dicts for the bag metadata). Imports no other package of this project,
so nrv_timers, nrv_sim and nrv_design may all depend on it (ament package ``nrv_ros``).
"""
