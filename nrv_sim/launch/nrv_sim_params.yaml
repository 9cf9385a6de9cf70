# ROS parameters of the NRV simulator node (ros2 run nrv_sim sim --ros-args --params-file THIS).
# Empty strings / .nan = the mission file's default. See docs/ros.md.
sim:
  ros__parameters:
    mission: ""            # mission YAML (default: nrv_sim/data/mission_nrv.yaml)
    aero_full: ""
    aero_nose: ""
    chute: ""
    ca_before: nominal     # nominal | min | max
    ca_after: nominal
    ca_history: ""         # tabulated C_A history CSV (overrides ca_before/ca_after)
    gamma0_deg: .nan       # entry flight-path angle [deg] (NaN = mission default, -27.55)
    density_scale: 1.0
    rate_factor: 0.0       # 0 = as fast as possible, 1 = real time, k = k x real time
    state_rate_hz: 100.0   # vehicle state + /clock rate in sim time
    state_mode: interpolate  # interpolate | exact
    lockstep_dt_s: 0.0     # 0 = event-driven exchanges; e.g. 0.001 = full 1 ms lockstep
    stop: touchdown        # touchdown | chute | separation
    summary_out: ""        # also write the summary JSON here
    wait_for_design: true  # start when the timer has loaded the design node's settings
    wait_for_subscribers: 1
    wait_for_recorder: false  # readiness handshake with the recorder (the launch file sets it with record:=true)
    started_out: ""        # write a small JSON here when the flight starts
    start_timeout_s: 120.0
    exchange_timeout_s: 5.0
    heartbeat_timeout_s: 1.25
    linger_s: 0.5
