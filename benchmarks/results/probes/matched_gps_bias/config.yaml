# Probe: the estimators' GPS bias model set to the simulated receiver's (world.yaml / GpsConfig defaults)
msckf:
  gps_bias_sigma_h_m: 4.5
  gps_bias_sigma_v_m: 5.0
  gps_bias_tau_s: 40.0
  gps_bias_cap_by_fix: false
smoother:
  gps_bias_sigma_h_m: 4.5
  gps_bias_sigma_v_m: 5.0
  gps_bias_tau_s: 40.0
  gps_bias_cap_by_fix: false
