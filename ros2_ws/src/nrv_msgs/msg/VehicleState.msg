# Vehicle state published by the simulator (nrv_sim sim node).
# header.stamp is sim time (the simulator is the only /clock publisher).
# SI units; every field name carries its unit.

uint8 PHASE_FULL_VEHICLE=0   # nose cone + recovery section, before separation
uint8 PHASE_NOSE=1           # after separation, before drogue/chute deployment
uint8 PHASE_DROGUE=2         # chute deployed (drogue stage)
uint8 PHASE_MAIN=3           # main chute
uint8 PHASE_LANDED=4         # touchdown

std_msgs/Header header
float64 t_s                    # sim time since start of the flight [s]
float64 altitude_m             # geometric altitude [m]
float64 velocity_mps           # speed relative to the air [m/s]
float64 flight_path_angle_rad  # flight-path angle gamma, positive up [rad]
float64 downrange_m            # horizontal distance from start [m]
float64 mach                   # Mach number [-]
float64 reynolds_per_m         # unit Reynolds number [1/m]
float64 q_pa                   # dynamic pressure [Pa]
float64 ax_g                   # true axial specific force, drag / (mass g0) [g]: an ideal accelerometer's reading (the g-switch model's sensor errors are not in it)
float64 ca                     # axial-force coefficient in use [-]
float64 ca_min                 # lower bound of the aero table at this Mach/Re [-]
float64 ca_max                 # upper bound of the aero table at this Mach/Re [-]
float64 ca_nom                 # nominal of the aero table at this Mach/Re [-]
uint8 phase                    # one of PHASE_*
bool gswitch_closed            # the g-switch's output: true from its closure on (latched; after its dwell, on its samples if sampled)

# Co-simulation (docs/ros_interfaces.md)
uint64 seq                     # state sequence number (1, 2, ...; strictly increasing within a run)
bool exchange                  # true: the timer must acknowledge this state (TimerStatus.last_input_seq = seq)
