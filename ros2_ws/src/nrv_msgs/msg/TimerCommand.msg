# Command from the timer node to the vehicle (simulator). header.stamp is sim time.
uint8 SEPARATION=1
uint8 CHUTE_DEPLOY=2

std_msgs/Header header
uint8 command       # SEPARATION or CHUTE_DEPLOY
float64 t_fire_s    # sim time at which the timer fired [s]; the simulator applies the command at this time
uint64 seq          # command sequence number
