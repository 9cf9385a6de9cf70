# Dispersion model of the NRV Monte Carlo campaigns (python -m nrv_sim.montecarlo --dispersions FILE).
format: nrv-dispersions/1
provenance: >-
  The C_A band [C_A_min, C_A_max] is the paper's aerodynamic uncertainty (its Mach/Reynolds
  dependence is in aero_full_vehicle.csv / aero_nose.csv). Every other number below is a project
  engineering assumption, not a measurement and not from the paper: the values the project's
  Monte Carlo has used since it was written (nrv_sim/montecarlo.py DEFAULTS), chosen as typical
  orders of magnitude for a sounding-rocket-launched re-entry test vehicle. Replace them with the
  range's and the hardware vendor's numbers before a real sign-off.
# 1-sigma of independent (unless correlated below) normal dispersions; 0 switches one off.
# Clipping keeps every lane physical (same rules as the in-memory Monte Carlo).
sigmas:
  density_sigma: 0.03       # atmospheric density scale factor (1 + sigma z), clipped to [0.5, 1.5]
  mass_sigma: 0.01          # vehicle mass scale (both stages), clipped to [0.8, 1.2]
  v0_sigma_fps: 30.0        # entry speed at 100 kft, ft/s; at least 10 % of the nominal speed
  gamma0_sigma_deg: 0.1     # entry flight-path angle, deg; clipped to [-89.9, -1]
  clock_sigma_ppm: 100.0    # timer clock drift, ppm
  threshold_sigma_g: 0.5    # g-switch threshold offset, g; the switch closes above 10 % of its threshold
sources:
  density_sigma: "assumption: day-to-day density variation of a few percent at 20-30 km altitude (order of magnitude of standard-atmosphere vs. measured profiles); unverified"
  mass_sigma: "assumption: weighing and ballast tolerance of the flight article; unverified"
  v0_sigma_fps: "assumption: booster burnout / re-entry state dispersion at 100 kft; unverified"
  gamma0_sigma_deg: "assumption: same source as the entry speed; unverified"
  clock_sigma_ppm: "assumption: a +-100 ppm class quartz oscillator taken as 1-sigma; unverified"
  threshold_sigma_g: "assumption: g-switch setting tolerance of about 1.5 % of a 35 g threshold; unverified"
# Correlations between the normal dispersions above (pairs; the matrix must be positive definite).
# None by default: no data to support any.
correlations: []
#  - {a: density_sigma, b: mass_sigma, rho: 0.0}
# The C_A model inside the band: C_A = C_A_min + f (C_A_max - C_A_min), f in [0, 1].
#   per_segment:        f uniform(0, 1), constant in time, drawn independently before and after
#                       separation (the project's default since the first Monte Carlo);
#   per_flight:         one f per flight, the same before and after separation;
#   correlated_in_time: f(t) = Phi(z(t)) piecewise constant on segments of segment_s seconds
#                       over [0, t_end_s], z a stationary Gaussian process with correlation
#                       exp(-|t_i - t_j| / correlation_time_s) (Gaussian copula: f is uniform(0, 1)
#                       at every instant, as in the other two models).
ca:
  model: per_segment
  correlation_time_s: 5.0
  segment_s: 2.0
  t_end_s: 40.0
  source: "paper: the band; project assumption: the law of f inside it (no data on how C_A wanders inside its band)"
