# The paper's NRV mission: initial state at 100 kft, the paper's optimal timer settings
# (Table 3) and the recovery criteria. English units at this edge; SI inside.
format: nrv-mission/1
files:
  vehicle: vehicle_nrv.yaml
  aero_full_vehicle: aero_full_vehicle.csv
  aero_nose: aero_nose.csv
  chute: chute_nrv.yaml
initial:                       # paper Table 1 and text (trajectories start at 100 kft)
  altitude_ft: 100000
  velocity_fps: 19104
  flight_path_angle_deg: -27.55   # paper Table 3 optimum
  downrange_ft: 0
timer:                         # paper Table 3
  threshold_g: 35
  t_sep_s: 2.5                 # after A_x = 35 g
  t_cd_s: 8.14                 # after separation
criteria:                      # paper "Design Problem"; touchdown limit is ours
  q_deploy_min_psf: 800
  q_deploy_max_psf: 2400
  deploy_altitude_min_ft: 1500
  touchdown_speed_max_fps: 35
  ground_altitude_ft: 0
integration:
  rtol: 1.0e-10
  atol_altitude_m: 1.0e-6
  max_step_s: 0.25
  t_max_s: 3600
