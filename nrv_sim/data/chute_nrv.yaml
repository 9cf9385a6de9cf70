# Recovery parachute system for the NRV nose section (the paper names none: this is our design).
format: nrv-chute/1
provenance: >-
  Project design, sized with Knacke, "Parachute Recovery Systems Design Manual" (NWC TP 6575):
  deployment is near Mach 1.3 at ~2000 psf, so the first canopy is a supersonic-capable
  conical ribbon drogue (C_D0 0.50-0.55 on nominal area, opening-force factor C_x ~1.05,
  fill constant n ~ 14 for ribbon canopies, linear drag-area growth j = 1). The main is a
  solid flat circular canopy (C_D0 0.75-0.80, C_x ~1.7, growth exponent j = 2; fill constant n ~ 8
  taken for solid canopies) sized for a ~25 ft/s sea-level touchdown of the 40.8 lb nose section:
  v_e = sqrt(2 W / (rho0 C_D S)). The drogue is released at main line stretch. Fill constants are
  textbook values, not test data (unverified).
drogue:
  type: conical ribbon
  nominal_diameter_ft: 1.5
  drag_coefficient: 0.50
  deployment_lag_s: 0.10          # chute command -> line stretch (mortar deployment)
  fill_constant_n: 14
  growth_exponent: 1
  opening_force_factor: 1.05
main:
  type: solid flat circular
  nominal_diameter_ft: 9.5
  drag_coefficient: 0.78
  delay_after_drogue_open_s: 5.0  # drogue full open -> main line stretch (pyrotechnic cutter timer)
  fill_constant_n: 8
  growth_exponent: 2
  opening_force_factor: 1.7
