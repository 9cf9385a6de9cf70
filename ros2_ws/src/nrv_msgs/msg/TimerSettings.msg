# Settings of the onboard timer (what the design node pushes through LoadTimerSettings).
float64 threshold_g   # g-switch threshold on the sensed axial acceleration [g]
float64 t_sep_s       # delay from arming to separation [s]
float64 t_cd_s        # delay from separation to chute deployment [s]
string design_id      # identifier of the design these settings come from
string design_hash    # hash of the data (vehicle/aero/criteria) the design was made with
string run_id         # the run the settings are for (nrv_ros.common run id); empty = untagged, accepted
                      # (a timer of another run refuses them: docs/ros.md "Run isolation")
