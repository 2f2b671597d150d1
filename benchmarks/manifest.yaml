# Every committed result under benchmarks/results/ and the command that regenerates it.
#
#   python -m benchmarks                 # list the entries and their state
#   python -m benchmarks run NAME ...    # regenerate entries (run --all: every entry, in order)
#   python -m benchmarks page            # rewrite docs/results.md from the committed files
#
# Run from the repository root. An entry:
#   group, what          where docs/results.md puts it, and what it measures (one line)
#   commands             run in order from the repository root (`python` is the running
#                        interpreter, `gpsvwo` the CLI); the last one writes the record
#   collect              optional: {from: DIR, to: FOLDER, files: [GLOB, ...]} copied into
#                        benchmarks/results/FOLDER after the commands (for `gpsvwo bench` and
#                        `gpsvwo demo`, which write a whole work folder)
#   outputs              the files it writes, relative to benchmarks/results/ (globs allowed)
#   inputs               files under benchmarks/results/ it reads (not results)
#   records              the JSON files that carry the provenance (default: the .json outputs)
#   code                 extra paths whose changes make the entry stale (always counted:
#                        gpsvwo/, frontend/, backends/ and the folder of each benchmarks/ script)
#   needs                what must exist besides the repository (data kept outside it, ...)
#   runtime              how long it takes: a path into the record (as for figures, below) of
#                        a recorded wall time in seconds, or a text; the provenance's own
#                        wall_s / cpu_s win when the record has them
#   provenance_incomplete  why the committed record lacks provenance (a file written before
#                        provenance existed); remove it when the entry is regenerated
#   figures              [label, path, unit(, format)] shown on docs/results.md; a path walks
#                        the record's keys separated by "/" ([...] quotes a key holding "/"),
#                        a number indexes a list, * takes every item, and a final |max, |min,
#                        |absmax, |range or |sum reduces a list
#   tables               {title, rows: PATH, columns: [[header, PATH], ...]}: one row per item
#                        of a mapping (its key first) or a list
#   embed                Markdown files of the outputs shown verbatim ({file, table_only})

entries:
  # ------------------------------------------------------------------ accuracy (Table I)
  suite:
    group: Accuracy
    what: Table I on six simulated KAIST-format drives (feature-level camera), both back-ends, every variant, plus the real rows
    commands:
      - python benchmarks/suite/run_suite.py --work /tmp/gpsvwo-suite --jobs 2
    outputs: [suite/results.json, suite/results_real.json, suite/table.md, suite/table_in_E.md,
              suite/table_real.md, suite/table_real_in_E.md, suite/*.png]
    needs: the real rows use the maintainers' recordings (Plaza1, the KITTI excerpt, the Husky bag) when they are present
    runtime: suite/wall_s
    embed:
      - {file: suite/table.md}
      - {file: suite/table_in_E.md}
      - {file: suite/table_real.md}
      - {file: suite/table_real_in_E.md}

  suite_rendered:
    group: Accuracy
    what: the same six drives rendered to 1280x560 Bayer images, both back-ends on the KLT front-end
    commands:
      - python benchmarks/suite/run_suite.py --images --jobs 2
    outputs: [suite_rendered/results.json, suite_rendered/table.md, suite_rendered/table_in_E.md,
              suite_rendered/*.png]
    needs: about 7 GB of scratch space for the rendered drives (/tmp/gpsvwo-suite-rendered)
    runtime: suite/wall_s
    provenance_incomplete: written before provenance existed
    embed:
      - {file: suite_rendered/table.md}
      - {file: suite_rendered/table_in_E.md}

  probe_matched_gps_bias:
    group: Accuracy
    what: a diagnosis, not a setting -- the suite's drives with the estimators given the simulated receiver's own GPS-bias model
    commands:
      - gpsvwo bench --datasets /tmp/gpsvwo-suite/sequences/city-s1 /tmp/gpsvwo-suite/sequences/city-s2
        /tmp/gpsvwo-suite/sequences/city-slip-s3 /tmp/gpsvwo-suite/sequences/outage-s1
        /tmp/gpsvwo-suite/sequences/noisy-gps-s1 /tmp/gpsvwo-suite/sequences/city-s4
        --variants gps-vwo --jobs 1 --config benchmarks/results/probes/matched_gps_bias/config.yaml
        --no-plots --out /tmp/gpsvwo-probe-matched --force --no-progress
    collect: {from: /tmp/gpsvwo-probe-matched, to: probes/matched_gps_bias,
              files: [results.json, table.md, table_in_E.md]}
    inputs: [probes/matched_gps_bias/config.yaml]
    outputs: [probes/matched_gps_bias/results.json, probes/matched_gps_bias/table.md,
              probes/matched_gps_bias/table_in_E.md]
    needs: the suite's simulated drives in /tmp/gpsvwo-suite/sequences (run the suite entry first)
    runtime: wall_s
    provenance_incomplete: written before provenance existed
    embed:
      - {file: probes/matched_gps_bias/table.md, table_only: true}
      - {file: probes/matched_gps_bias/table_in_E.md, table_only: true}

  demo:
    group: Accuracy
    what: "`gpsvwo demo`: a 1 km simulated city drive (seed 1), both back-ends, every variant"
    commands:
      - gpsvwo demo --out /tmp/gpsvwo-results-demo --force --no-progress
    collect: {from: /tmp/gpsvwo-results-demo, to: demo,
              files: [results.json, table.md, table_in_E.md, plots/*.png]}
    outputs: [demo/results.json, demo/table.md, demo/table_in_E.md, demo/*.png]
    runtime: wall_s
    embed:
      - {file: demo/table.md}
      - {file: demo/table_in_E.md, table_only: true}

  msckf_city_targets:
    group: Accuracy
    what: the MSCKF on simulated city drives with KAIST-like GPS, ideal / miscalibrated / slipping wheels, seeds 1-3, and the image timing
    commands:
      - python benchmarks/msckf/city_targets.py --seeds 1 2 3 --decompose --images-duration-s 90
    outputs: [msckf_city_targets.json, msckf_city_targets.png]
    runtime: invocations/0/combined/*/invocations/0/wall_s|sum
    provenance_incomplete: written before provenance existed; merged from four partial runs
    tables:
      - title: SE(3)-aligned ATE (m), seeds 1 / 2 / 3
        rows: summary
        columns:
          - [GPS, gps_ate_m]
          - [VWO, VWO_ate_m]
          - [GPS-VWO-fixed, GPS-VWO-fixed_ate_m]
          - [GPS-VWO, GPS-VWO_ate_m]
          - [GPS-VWO / GPS, ratio_gps_vwo_to_gps]
          - [GPS-VWO / GPS mean, ratio_gps_vwo_to_gps_mean]
          - [GPS-VWO without camera, GPS-VWO (no camera)_ate_m]
          - [target ratio <= 0.5 met, target_ratio_le_0.5_met]
    figures:
      - ["KLT on rendered images, median ms per frame", "images/GPS-VWO, KLT on 1280x560 images/ms_per_frame_median", "ms"]
      - ["the same drive feature-level, median ms per frame", "images/GPS-VWO, feature-level (same drive)/ms_per_frame_median", "ms"]

  smoother_vs_msckf_latest:
    group: Accuracy
    what: filter against smoother on four 180 s simulated city drives, the default lag only
    commands:
      - python benchmarks/smoother/compare.py --lags 1.1 --no-options --out benchmarks/results/smoother_vs_msckf_latest.json
    outputs: [smoother_vs_msckf_latest.json, smoother_vs_msckf_latest.png]
    runtime: wall_s
    tables:
      - title: msckf / smoother
        rows: pairs
        columns:
          - [GPS ATE m, msckf/gps_ate_rmse_m]
          - [ATE m msckf, msckf/ate_rmse_m]
          - [ATE m smoother, smoother/ate_rmse_m]
          - [ATE in E m msckf, msckf/ate_rmse_unaligned_m]
          - [ATE in E m smoother, smoother/ate_rmse_unaligned_m]
          - [CPU s msckf, msckf/cpu_s]
          - [CPU s smoother, smoother/cpu_s]
          - [peak RSS MB msckf, msckf/peak_rss_mb]
          - [peak RSS MB smoother, smoother/peak_rss_mb]
    figures:
      - [geometric mean of the ATE ratios smoother / msckf, summary/ate_ratio_geomean, ""]
      - [geometric mean of the CPU ratios, summary/cpu_ratio_geomean, ""]
      - [goal smoother <= msckf at <= 2x its runtime met on, summary/goal_met_on, ""]

  smoother_vs_msckf:
    group: Accuracy
    what: filter against smoother with the lag sweep and the option runs (older defaults of both back-ends)
    commands:
      - python benchmarks/smoother/compare.py
    outputs: [smoother_vs_msckf.json, smoother_vs_msckf.png]
    runtime: about an hour
    provenance_incomplete: written before provenance existed; from a work tree with uncommitted changes
    tables:
      - title: msckf / smoother
        rows: pairs
        columns:
          - [GPS ATE m, msckf/gps_ate_rmse_m]
          - [ATE m msckf, msckf/ate_rmse_m]
          - [ATE m smoother, smoother/ate_rmse_m]
          - [CPU s msckf, msckf/cpu_s]
          - [CPU s smoother, smoother/cpu_s]
      - title: smoother lag sweep (first drive)
        rows: lag_sweep
        columns:
          - [ATE m, ate_rmse_m]
          - [CPU s, cpu_s]
          - [peak RSS MB, peak_rss_mb]
    figures:
      - [geometric mean of the ATE ratios smoother / msckf, summary/ate_ratio_geomean, ""]
      - [geometric mean of the CPU ratios, summary/cpu_ratio_geomean, ""]

  smoother_real:
    group: Accuracy
    what: the smoother next to the MSCKF on the first 300 s of the real sequences
    commands:
      - python benchmarks/smoother/real_side_by_side.py --max-seconds 300
    outputs: [smoother_real.json, smoother_real.png]
    code: [benchmarks/real]
    needs: the maintainers' recordings (Plaza1, the KITTI excerpt, the Husky bag); skipped without them
    runtime: wall_s
    provenance_incomplete: written before provenance existed
    tables:
      - title: "msckf / smoother: ATE (Husky: RMS horizontal GPS residual), m"
        rows: runs
        columns:
          - [gps-vwo msckf, gps-vwo/msckf/ate_rmse_m]
          - [gps-vwo smoother, gps-vwo/smoother/ate_rmse_m]
          - [gps-vwo-fixed msckf, gps-vwo-fixed/msckf/ate_rmse_m]
          - [gps-vwo-fixed smoother, gps-vwo-fixed/smoother/ate_rmse_m]
          - [CPU s msckf, gps-vwo/msckf/cpu_s]
          - [CPU s smoother, gps-vwo/smoother/cpu_s]
    embed: []

  real_plaza1:
    group: Accuracy
    what: Plaza1 (real wheel odometry, RTK ground truth, simulated white GPS), the MSCKF without camera
    commands:
      - python benchmarks/real/run_plaza1.py
    outputs: [real_plaza1.json, real_plaza1.png]
    code: [benchmarks/msckf]
    needs: the maintainers' Plaza1 recording; skipped without it
    runtime: wall_s_total
    provenance_incomplete: written before provenance existed
    figures:
      - [GPS ATE, gps_ate_m, "m"]
    tables:
      - title: runs
        rows: runs
        columns:
          - [ATE m, ate_rmse_m]
          - [ATE / GPS, ratio_to_gps_ate]
          - [final yaw error deg, final_yaw_error_deg]
          - [final yaw sigma deg, final_yaw_sigma_deg]

  real_kitti:
    group: Accuracy
    what: the KITTI excerpt (real images, wheel ticks from the ground truth, left diameter +2 %), VWO with and without the camera
    commands:
      - python benchmarks/real/run_kitti.py --mosaic inverse
    outputs: [real_kitti.json, real_kitti.png]
    code: [benchmarks/msckf]
    needs: the maintainers' KITTI excerpt; skipped without it
    runtime: wall_s_total
    figures:
      - [VWO ATE with the camera, verdict/vwo_ate_camera_m, "m"]
      - [VWO ATE without the camera, verdict/vwo_ate_no_camera_m, "m"]
      - [heading drift with the camera, verdict/heading_drift_camera_deg, "deg"]
      - [heading drift without the camera, verdict/heading_drift_no_camera_deg, "deg"]
    tables:
      - title: runs
        rows: runs
        columns:
          - [ATE m, ate_rmse_m]
          - [visual updates, visual_updates]

  real_husky:
    group: Accuracy
    what: the Husky bag (real consumer GPS and wheel odometry, no ground truth), the MSCKF without camera
    commands:
      - python benchmarks/real/run_husky.py
    outputs: [real_husky.json, real_husky.png]
    code: [benchmarks/msckf]
    needs: the maintainers' Husky bag; skipped without it
    runtime: wall_s_total
    tables:
      - title: GPS residuals against the estimate (no ground truth)
        rows: runs
        columns:
          - [fixes used, gps_used]
          - [fixes rejected, gps_rejected]
          - [horizontal residual RMS m, gps_residuals/horizontal_m/rms]
          - [horizontal residual p95 m, gps_residuals/horizontal_m/p95]

  # ------------------------------------------------------------------ paper figures, observability
  msckf_fig2:
    group: Extrinsic convergence and observability
    what: "paper Fig. 2: the V->E extrinsic rotation converging from large initial errors (120 s simulated drive, white GPS)"
    commands:
      - python benchmarks/msckf/fig2_extrinsic_convergence.py --drive sim --duration-s 120 --seed 1 --n 9
    outputs: [msckf_fig2.json, msckf_fig2.png]
    runtime: wall_s_total
    provenance_incomplete: written before provenance existed; from a snapshot without git
    figures:
      - ["yaw from -170..170 deg, largest final error", "runs/yaw/*/summary/yaw/final_error_deg|absmax", "deg"]
      - ["yaw, final sigma", "runs/yaw/*/summary/yaw/final_sigma_deg|max", "deg"]
      - ["yaw, time to within 2 deg", "runs/yaw/*/summary/yaw/converged_within_2deg_after_s|range", "s"]
      - ["pitch from -80..80 deg, largest final error", "runs/pitch/*/summary/pitch/final_error_deg|absmax", "deg"]
      - ["roll from -80..80 deg, largest final error", "runs/roll/*/summary/roll/final_error_deg|absmax", "deg"]
      - ["3-DoF from (20, 0, 0) deg, final rotation error", runs/3dof/0/summary/rotation_angle/final_deg, "deg"]

  msckf_fig2_plaza1:
    group: Extrinsic convergence and observability
    what: Fig. 2 on Plaza1's real wheel odometry (600 s)
    commands:
      - python benchmarks/msckf/fig2_extrinsic_convergence.py --drive plaza1 --duration-s 600 --seed 1 --n 9
    outputs: [msckf_fig2_plaza1.json, msckf_fig2_plaza1.png]
    needs: the maintainers' Plaza1 recording
    runtime: wall_s_total
    figures:
      - ["yaw from -170..170 deg, largest final error", "runs/yaw/*/summary/yaw/final_error_deg|absmax", "deg"]
      - ["yaw, final sigma", "runs/yaw/*/summary/yaw/final_sigma_deg|max", "deg"]

  msckf_fig3:
    group: Extrinsic convergence and observability
    what: "paper Fig. 3: distance error in E of GPS, VWO and GPS-VWO from yaw errors of 70 and 120 deg (300 s, white GPS)"
    commands:
      - python benchmarks/msckf/fig3_distance_error.py --duration-s 300 --seed 1
    outputs: [msckf_fig3.json, msckf_fig3.png]
    runtime: wall_s_total
    provenance_incomplete: written before provenance existed; from a snapshot without git
    tables:
      - title: distance error in E, m
        rows: methods
        columns:
          - [RMSE, distance_error/rmse_m]
          - [max, distance_error/max_m]

  appendix_riccati:
    group: Extrinsic convergence and observability
    what: "the paper's Appendix (eqs. 34-37, Fig. 7): which variance goes to zero on a straight line, and is it observable"
    commands:
      - python benchmarks/appendix_riccati.py
    outputs: [appendix_riccati.json, appendix_riccati.png]
    runtime: a few seconds
    figures:
      - ["P33 (yaw) after 20 s, over P(0)", riccati/final_variance_over_p0/P33, ""]
      - ["P11 after 20 s, over P(0)", riccati/final_variance_over_p0/P11, ""]
      - ["P22 after 20 s, over P(0)", riccati/final_variance_over_p0/P22, ""]
      - ["variance along the line of travel, over P(0)", riccati/final_variance_along_travel_over_p0, "", ".7f"]
      - ["RK4 against the closed form, largest difference", riccati/rk4_vs_closed_form_max_abs, ""]
      - ["1-DoF yaw EKF, largest final error", "kf_1dof_yaw/final_error_deg|absmax", "deg"]
      - ["1-DoF yaw EKF, final sigma", "kf_1dof_yaw/final_sigma_deg|max", "deg"]
      - ["3-DoF KF (Jacobians at the truth), sigma along the line of travel", "kf_3dof/kf_jacobians_at_truth/*/final_sigma_along_travel_deg|range", "deg"]
      - ["3-DoF EKF (Jacobians at the estimate), sigma along the line of travel", "kf_3dof/ekf_jacobians_at_estimate/*/final_sigma_along_travel_deg|range", "deg"]
      - [3-DoF prior sigma, kf_3dof/sigma0_deg, "deg"]

  msckf_alignment_consistency:
    group: Extrinsic convergence and observability
    what: is the V->E alignment's claimed yaw sigma honest -- normalized yaw errors of 360 alignments of 20 m
    commands:
      - python benchmarks/msckf/alignment_consistency.py --seeds 60 --starts-per-drive 6
    outputs: [msckf_alignment_consistency.json]
    runtime: wall_s
    tables:
      - title: normalized yaw error
        rows: results
        columns:
          - [alignments, n]
          - [normalized RMS, normalized_rms]
          - [inside +-1.96 sigma, fraction_within_1.96]
          - [inside +-3 sigma, fraction_within_3]
          - [median claimed sigma deg, sigma_deg_median]

  observability_filter:
    group: Extrinsic convergence and observability
    what: the empirical observability check on the running MSCKF, every case, noise-free and noisy
    commands:
      - python benchmarks/observability/filter_check.py --duration-s 40 --seeds 3 --out benchmarks/results/observability_filter.json
    outputs: [observability_filter.json, observability_filter.png]
    runtime: wall_s
    figures:
      - [noise-free cases, "noise_free|len", ""]
      - [noisy runs, "noisy|len", ""]
      - ["noisy runs, information gained along the noise-free nullspace (ratio to the prior)", "noisy/*/information_ratio_along_clean_nullspace/*|range", ""]

  # ------------------------------------------------------------------ evaluation
  se3_conditioning:
    group: Evaluation
    what: how far residual errors tilt an SE(3) alignment on nearly straight drives, by the conditioning kappa of the ATE's alignment rule
    commands:
      - python benchmarks/evaluation/se3_conditioning.py --out benchmarks/results/se3_conditioning.json
    outputs: [se3_conditioning.json]
    runtime: a few seconds
    figures:
      - [drives, trials, ""]
      - [drives that keep SE(3) (kappa >= 5), kept, ""]
      - ["their tilt, p95", kept_tilt_p95_deg, "deg"]
      - ["their tilt, max", kept_tilt_max_deg, "deg"]
    tables:
      - title: tilt of the SE(3) alignment by kappa band
        rows: bands
        columns:
          - [kappa from, kappa_from]
          - [kappa to, kappa_to]
          - [drives, drives]
          - [median deg, tilt_median_deg]
          - [p95 deg, tilt_p95_deg]
          - [max deg, tilt_max_deg]

  # ------------------------------------------------------------------ reliability
  faults:
    group: Reliability
    what: fault injection -- GPS jumps, outage, camera blackout, wheel slip, GPS clock backwards, standstill -- on both back-ends
    commands:
      - python benchmarks/faults/run_faults.py --work /tmp/gpsvwo_faults --jobs 2
    outputs: [faults.json, faults.md, faults.png]
    runtime: wall_s
    embed:
      - {file: faults.md, table_only: true}

  long_run:
    group: Reliability
    what: a simulated 12 km city drive on both back-ends, memory against the distance driven
    commands:
      - python benchmarks/long_run/run_long.py --work /tmp/gpsvwo_long --probe
    outputs: [long_run.json, long_run.png]
    code: [benchmarks/faults]
    runtime: runs/*/wall_s|sum
    provenance_incomplete: written before provenance existed
    tables:
      - title: runs
        rows: runs
        columns:
          - [km, length_km]
          - [finished, finished]
          - [ATE m, ate_se3_m]
          - [peak RSS MB, peak_rss_mb]
          - [wall s, wall_s]
      - title: peak RSS of the first 60 s only (start-up)
        rows: startup_probe/runs
        columns:
          - [peak RSS MB, peak_rss_mb]
    figures:
      - ["msckf, RSS growth after the first km", summary/msckf/rss_slope_mb_per_km_after_1km, "MB/km"]
      - ["smoother, RSS growth after the first km", summary/smoother/rss_slope_mb_per_km_after_1km, "MB/km"]

  # ------------------------------------------------------------------ front-end
  tracking_kitti:
    group: Front-end
    what: the KLT tracker on the real KITTI excerpt -- Sampson epipolar error against the ground truth, track lengths
    commands:
      - python benchmarks/tracking/kitti_sampson.py
    outputs: [tracking_kitti.json]
    code: [benchmarks/real]
    needs: the maintainers' KITTI excerpt
    runtime: a few seconds
    figures:
      - ["Sampson error, median", sampson_median_px, "px"]
      - ["Sampson error, p90", sampson_p90_px, "px"]
      - [matches, matches, ""]
      - ["track length of the matched tracks, median", track_length_median, "frames"]
      - [matched tracks reaching 5 frames, track_length_fraction_ge5_matched, ""]
      - ["tracks per frame, median", tracks_per_frame_median, ""]
      - [RANSAC inlier ratio, inlier_ratio, ""]
      - [corners never matched in the next frame, single_observation_fraction, ""]
      - ["why the matched tracks ended", track_ends_matched, ""]
      - ["geometric life of the matched tracks, median", geometric_life_median_matched, "frames"]
      - [matched tracks reaching their geometric life, matched_reaching_geometric_life_fraction, ""]

  tracking_speed_kitti:
    group: Front-end
    what: decoding against tracking, per frame, on the KITTI frames scaled to 1280x560 Bayer PNGs
    commands:
      - python benchmarks/tracking/speed.py --out benchmarks/results/tracking_speed_kitti.json
    outputs: [tracking_speed_kitti.json]
    code: [benchmarks/real]
    needs: the maintainers' KITTI excerpt, and a machine with nothing else running (the ratio rises with the load)
    runtime: a few seconds
    figures:
      - ["decode, median", decode_ms_median, "ms"]
      - ["track, median", track_ms_median, "ms"]
      - ["ratio track / decode, median", ratio_track_over_decode_median, ""]

  tracking_speed:
    group: Front-end
    what: decoding against tracking, per frame, on a rendered 60 s drive (seed 3)
    commands:
      - python benchmarks/tracking/make_rendered.py /tmp/simrender/city60s3 --seed 3 --duration-s 60 --force
      - python benchmarks/tracking/speed.py --dataset /tmp/simrender/city60s3
    outputs: [tracking_speed.json]
    runtime: a few minutes (most of it rendering the drive)
    provenance_incomplete: written before provenance existed
    figures:
      - ["decode, median", decode_ms_median, "ms"]
      - ["track, median", track_ms_median, "ms"]
      - ["ratio track / decode, median", ratio_track_over_decode_median, ""]

  tracking_rendered_seed1_30s:
    group: Front-end
    what: KLT tracking error against the true projections on a rendered 30 s drive (seed 1)
    commands:
      - python benchmarks/tracking/make_rendered.py /tmp/simrender/city30 --seed 1 --duration-s 30 --force
      - python benchmarks/tracking/rendered_accuracy.py /tmp/simrender/city30 --out benchmarks/results/tracking_rendered_seed1_30s.json
    outputs: [tracking_rendered_seed1_30s.json]
    runtime: a few minutes (most of it rendering the drive)
    figures: &rendered_figures
      - ["landmark tracks, error against the true projection, median", tracking_error_median_px, "px"]
      - ["landmark tracks, drift only, median", tracking_error_drift_median_px, "px"]
      - ["all tracks against the ray-cast point, median", all_tracks_error_median_px, "px"]
      - [landmark tracks, landmark_tracks, ""]
      - ["live tracks per frame, median", tracks_per_frame_median, ""]
      - ["live tracks per frame, min", tracks_per_frame_min, ""]

  tracking_rendered_seed2_30s:
    group: Front-end
    what: the same on a rendered 30 s drive, seed 2
    commands:
      - python benchmarks/tracking/make_rendered.py /tmp/simrender/city30s2 --seed 2 --duration-s 30 --force
      - python benchmarks/tracking/rendered_accuracy.py /tmp/simrender/city30s2 --out benchmarks/results/tracking_rendered_seed2_30s.json
    outputs: [tracking_rendered_seed2_30s.json]
    runtime: a few minutes (most of it rendering the drive)
    provenance_incomplete: written before provenance existed
    figures: *rendered_figures

  tracking_rendered_seed3_60s:
    group: Front-end
    what: the same on a rendered 60 s drive, seed 3
    commands:
      - python benchmarks/tracking/make_rendered.py /tmp/simrender/city60s3 --seed 3 --duration-s 60 --force
      - python benchmarks/tracking/rendered_accuracy.py /tmp/simrender/city60s3 --out benchmarks/results/tracking_rendered_seed3_60s.json
    outputs: [tracking_rendered_seed3_60s.json]
    runtime: a few minutes (most of it rendering the drive)
    provenance_incomplete: written before provenance existed
    figures: *rendered_figures

  tracking_length_vs_precision:
    group: Front-end
    what: what the estimator gets from longer tracks -- every tracker profile on KITTI and on a rendered drive, side by side
    commands:
      - python benchmarks/tracking/make_rendered.py /tmp/simrender/city30 --seed 1 --duration-s 30 --force
      - python benchmarks/tracking/length_vs_precision.py --rendered /tmp/simrender/city30
    outputs: [tracking_length_vs_precision.json]
    code: [benchmarks/real]
    needs: the maintainers' KITTI excerpt
    runtime: a few minutes
    provenance_incomplete: written before provenance existed
    tables:
      - title: profiles
        rows: profiles
        columns:
          - [KITTI track length median, kitti_track_length_median]
          - [KITTI share >= 5 frames, kitti_fraction_ge5]
          - [Sampson median px, kitti_sampson_median_px]
          - [Sampson p90 px, kitti_sampson_p90_px]
          - [rendered median px, rendered_error_median_px]
          - [rendered p90 px, rendered_error_p90_px]
          - [KITTI VWO ATE m, kitti_vwo_ate_m]
          - [KITTI GPS-VWO ATE m, kitti_gps-vwo_ate_m]

  wheel_speed:
    group: Front-end
    what: CPU time of the wheel front-end -- per wheel sample, per keyframe delta, and the driver with 10 Hz keyframes
    commands:
      - python benchmarks/frontend/wheel_speed.py --samples 100000 --out benchmarks/results/wheel_speed.json
    outputs: [wheel_speed.json]
    runtime: a few seconds
    figures:
      - [per wheel sample, us_per_wheel_sample, "us"]
      - [per 0.1 s keyframe delta, ms_per_keyframe_delta, "ms"]
      - [per keyframe delta with Jacobians, ms_per_keyframe_delta_with_jacobians, "ms"]
      - ["the driver, per wheel sample with 10 Hz keyframes", driver_us_per_wheel_sample_incl_10hz_keyframes, "us"]

  # ------------------------------------------------------------------ simulator
  simulate_speed:
    group: Simulator
    what: "wall time of `gpsvwo simulate --scenario city --duration-s 600`, feature level and with images"
    commands:
      - python benchmarks/simulate_speed.py --images
    outputs: [simulate_speed.json]
    runtime: runs/*/wall_s|sum
    provenance_incomplete: written before provenance existed
    tables:
      - title: runs
        rows: runs
        columns:
          - [mode, mode]
          - [km, length_km]
          - [wall s, wall_s]
          - [camera stage s, stages_s/camera]
          - [rendering s, stages_s/images]
          - [load before / after, load_average_before_after]

  render_speed:
    group: Simulator
    what: the image renderer's cost per frame (one core) and render_frames on 2 processes
    commands:
      - python benchmarks/render_speed.py
    outputs: [render_speed.json]
    runtime: about a minute
    figures:
      - ["render, CPU per frame", cpu_ms_per_frame/render, "ms"]
      - ["write PNG, CPU per frame", cpu_ms_per_frame/write_png, "ms"]
      - ["render_frames on 2 processes, wall per frame", render_frames/ms_per_frame_wall, "ms"]
