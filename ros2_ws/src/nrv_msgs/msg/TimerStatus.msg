# Latched status of the timer node (publish/subscribe with TRANSIENT_LOCAL, depth 1).
# header.stamp is sim time.

uint8 STATE_SAFE=0        # waiting for the g-switch
uint8 STATE_ARMED=1       # armed, separation timer running
uint8 STATE_SEPARATED=2   # separation fired, chute timer running
uint8 STATE_CHUTE=3       # chute deployment fired

std_msgs/Header header
uint8 state               # one of STATE_*
bool locked               # settings can no longer be changed (armed or later)
float64 t_arm_s           # sim time of arming [s] (NaN until armed)
float64 t_sep_fire_s      # sim time the separation command fired [s] (NaN until fired)
float64 t_cd_fire_s       # sim time the chute-deploy command fired [s] (NaN until fired)
float64 next_wakeup_s     # co-simulation: next sim time at which the outputs can change without new input [s] (inf if none)
float64 watch_level_g     # level the g-switch comparator watches [g]
int8 watch_direction      # +1: waiting for ax >= watch level, -1: for ax < watch level, 0: nothing watched
TimerSettings settings    # settings in effect
uint64 seq                # status sequence number

# Co-simulation acknowledgement (docs/ros_interfaces.md)
uint64 last_input_seq     # seq of the last VehicleState the timer processed
float64 last_input_t_s    # t_s of that state [s] (NaN before the first state)
uint64 n_commands         # TimerCommands published so far (the simulator waits until it has them all)
float64 clock_tick_s      # timer resolution [s] (hardware model; 0 = ideal)
uint64 settings_version   # number of settings loads accepted (0 = power-on defaults)
