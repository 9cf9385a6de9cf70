# Parameters of the engineering build-up of the C_A tables (nrv_sim/aero_buildup.py).
# Geometry comes from vehicle_nrv.yaml. Values marked "calibrated" are fitted by
# `python -m nrv_sim.tools.buildup --calibrate` to the paper's four check cases at the
# paper's design point, inside the plausible ranges given beside them.
format: nrv-aero-buildup/1
parameters:
  full_vehicle:
    k_p: 1.08                 # Taylor-Maccoll / Newtonian on the cone, plausible 1.0-1.15
    k_f: 0.8000               # friction multiplier on the free-stream reference-temperature estimate, plausible 0.8-3.0 (calibrated)
    wall_temperature_k: 1000  # cone wall (ablating nosetip, hot heat shield)
    k_b: 0.7                  # supersonic base pressure Cp_b = -k_b/M^2, plausible 0.5-1.0
    cpb_transonic: 0.35       # |Cp_b| plateau near M = 1
    cpb_subsonic: 0.15        # |Cp_b| below M = 0.8
    transition_nominal_ft: 65500   # paper (Ref. 7)
    transition_early_ft: 72300     # paper
    transition_late_ft: 58700      # paper
    transition_width_ft: 3000      # altitude over which the transition front moves over the body
    band: 0.1284              # HABS vs flight-test error band, plausible 0.03-0.25 (calibrated)
  nose_section:
    k_p: 1.08
    k_f: 1.9016               # plausible 0.8-3.0: free-stream reference temperature underestimates cone friction (calibrated)
    wall_temperature_k: 600
    k_b: 1.1163               # Cp_b = -k_b/M^2, plausible 0.4-1.2 (calibrated)
    cpb_transonic: 0.2932     # |Cp_b| plateau near M = 1, plausible 0.15-0.5 (calibrated)
    cpb_subsonic: 0.3000      # |Cp_b| below M = 0.8, plausible 0.08-0.30 (calibrated)
    band: 0.0963              # Ref. 8 parameter-bound band at M >= 3, plausible 0.05-0.30 (calibrated)
    band_transonic: 0.3001    # band at M <= 1.5, plausible 0.05-0.35 (calibrated)
