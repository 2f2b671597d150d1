# The simulated world of the issue-7 suite (SimulationConfig overrides, docs/simulation.md).
#
# The simulator's default car has a perfect wheel calibration: the file it writes holds the
# true diameters and wheelbase. No real car has that, and with it the simulated VWO drifts
# 0.2-0.4 m over 2.5 km, some thirty times less than the real KAIST VWO of the paper's
# Table I (11 m over 2.5 km on urban25). The suite's world therefore writes a calibration
# that is off the truth, as a real one is: the left diameter by +0.5 % and the wheelbase by
# +1 %. These values were chosen once, before the suite was run, and are the same for every
# back-end and variant; no estimator reads them (the estimators only see the written file).
wheel:
  written_left_diameter_scale: 1.005
  written_wheelbase_scale: 1.01
