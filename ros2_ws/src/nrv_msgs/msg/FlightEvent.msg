# A flight event (arming, separation, chute deployment, touchdown, fault, ...). header.stamp is sim time.
std_msgs/Header header
string name            # event name, e.g. "arm", "separation", "chute_deploy", "touchdown", "fault"
float64 t_s            # sim time of the event [s]
float64 altitude_m     # geometric altitude [m]
float64 velocity_mps   # speed [m/s]
float64 q_pa           # dynamic pressure [Pa]
float64 mach           # Mach number [-]
string detail          # free text (e.g. fault reason)
