# Post-flight summary published once at the end of the run (latched).
std_msgs/Header header
string json        # flight summary JSON, same schema as `python -m nrv_sim fly --json`
bool touchdown     # the flight reached touchdown
bool fault         # the run ended with a fault (node died / stopped answering)
