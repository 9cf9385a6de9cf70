# NRV (nosetip recovery vehicle), 6 deg sphere cone, before and after the aft-section jettison.
format: nrv-vehicle/1
name: NRV
provenance: >-
  Seed paper ("An Automated Scheme to Determine Design Parameters for a Recoverable
  Re-entry Vehicle"), Table 1 "Constants associated with NRV and its re-entry trajectory",
  values as printed (English units). The paper's row "L r_n" is read as the vehicle length L.
  The reference areas are the paper's S (0.775 ft^2 is 1.3% below pi d^2/4 for d = 1 ft; kept as printed).
full_vehicle:
  reference_area_ft2: 0.775
  base_diameter_ft: 1.0
  weight_lb: 102.9
  cone_half_angle_deg: 6.0
  nose_radius_in: 1.25
  length_ft: 3.833
nose_section:
  reference_area_ft2: 0.61978
  base_diameter_ft: 0.8883
  weight_lb: 40.8
  cone_half_angle_deg: 6.0
  nose_radius_in: 1.25
  length_ft: 3.302
