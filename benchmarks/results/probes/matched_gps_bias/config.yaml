# Probe: the estimators' GPS bias model set to the simulated receiver's (world.yaml / GpsConfig
# defaults). Both back-ends read the one gps.bias section. The committed record was made with
# the cap by the fix's reported sigma off (the former key gps_bias_cap_by_fix: false); the cap
# is now the behaviour (GPS_BIAS_CAP_BY_FIX, measured better), so a regenerated record has it.
gps:
  bias:
    sigma_h_m: 4.5
    sigma_v_m: 5.0
    tau_s: 40.0
