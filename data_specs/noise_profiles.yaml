# Synthetic 2D detector profiles (`synthetic:<name>` sources), read by dwbench.data.synthetic.
# What a profile must model and the sb-like calibration target: shared/specs/noise-profiles.md.
# FROZEN once calibrated: changing any number here changes every synthetic result downstream; add a new
# version (`NAME@N`) instead of editing a published one. `synthetic:NAME` selects the newest version,
# `synthetic:NAME@N` a given one; the store records which (`profile` attribute of the source).
#
# Version 1 (`sb-like@1`, `cpn-like@1`): confidence computed from the sampled error, a second heatmap mode at the
# true joint as strong as the keypoint's. Kept so that stores and numbers written with it stay reproducible; not
# comparable with version 2.
# Version 2 (`model: 2`): the keypoint is the decode of the detector's own rendered heatmap (the windowed
# soft-argmax DenseWarper uses) and the confidence its peak; the heatmap's amplitude, width and second mode
# follow from observable causes only (self-occlusion, the confusable limb's closeness, image speed, joint,
# action), never from the sampled error (dwbench/data/synthetic.py, _simulate_v2).
#
# Units: `*_box` values are fractions of the person's 2D box in that view and frame (the larger side of the
# bounding box of the ground-truth 2D joints, px), because a top-down detector (CPN, SimpleBaseline) works on
# a crop of that box and its errors are a roughly fixed number of heatmap pixels; `*_ms` milliseconds;
# `*_mm` millimetres; rates are events per second per view (per swap unit or per joint).
version: 2

# Body capsules for self-occlusion (dwbench.data.self_occlusion): [joint a, joint b, radius mm].
capsules: &capsules
  - [pelvis, thorax, 110]
  - [l_shoulder, r_shoulder, 70]
  - [neck_nose, head, 95]
  - [r_hip, r_knee, 70]
  - [r_knee, r_ankle, 50]
  - [l_hip, l_knee, 70]
  - [l_knee, l_ankle, 50]
  - [l_shoulder, l_elbow, 50]
  - [l_elbow, l_wrist, 40]
  - [r_shoulder, r_elbow, 50]
  - [r_elbow, r_wrist, 40]

# Relative error scale of each joint (h36m17 names): extremities are harder than the torso.
joint_scale: &joint_scale
  pelvis: 0.8
  r_hip: 0.85
  r_knee: 1.0
  r_ankle: 1.25
  l_hip: 0.85
  l_knee: 1.0
  l_ankle: 1.25
  spine: 0.8
  thorax: 0.8
  neck_nose: 0.9
  head: 1.1
  l_shoulder: 0.85
  l_elbow: 1.2
  l_wrist: 1.5
  r_shoulder: 0.85
  r_elbow: 1.2
  r_wrist: 1.5

# Left/right swap units: all pairs of a unit swap together (a detector confuses the whole lower limb).
swap_units: &swap_units
  legs: [[r_knee, l_knee], [r_ankle, l_ankle]]
  arms: [[r_elbow, l_elbow], [r_wrist, l_wrist]]

profiles:
  sb-like@1:
    description: >-
      SimpleBaseline-like 2D detector on Human3.6M. Ordinary error: per view, joint and coordinate, a sum of an
      AR(1) process (time constant tau_ms) carrying `correlated_fraction` of the variance and a white part,
      std sigma_box x joint_scale x (1 + occlusion_gain x self-occlusion) x box px. Gross failures: left/right
      swaps of knees+ankles or elbows+wrists (more likely while the two limbs overlap in the image) and
      outliers far from the joint (more likely while it is occluded), each lasting mean_duration_ms, with
      their rates multiplied by action_gross_factor (SimpleBaseline's Algebraic-Full errors are dominated by
      Greeting, SittingDown and Waiting). Confidence is a noisy logistic function of the error and occlusion.
    sigma_box: 0.0060
    correlated_fraction: 0.7
    tau_ms: 300
    occlusion_gain: 1.0
    joint_scale: *joint_scale
    capsules: *capsules
    swaps:
      units: *swap_units
      rate_per_s: 0.02
      mean_duration_ms: 400
      min_frames: 5
      proximity_box: 0.08
      proximity_floor: 0.2
    outliers:
      joints: [r_knee, r_ankle, l_knee, l_ankle, head, l_elbow, l_wrist, r_elbow, r_wrist]
      rate_per_s: 0.01
      mean_duration_ms: 300
      min_frames: 3
      distance_box: [0.12, 0.4]
      occlusion_weight: 3.0
    action_gross_factor: {Greeting: 10.0, SittingDown: 13.0, Waiting: 13.0}
    confidence:
      bias: 3.0
      error_slope: 1.2
      occlusion_slope: 1.0
      noise: 0.5
    modes:
      width_gain: 1.5
      swap_amplitude: 0.7
      proximity_amplitude: 0.6
      outlier_amplitude: 0.6
      second_sigma_scale: 1.5
    # Measured by benchmarks/calibrate_noise.py --profile sb-like (seed 0, all 26 S9 sequences, 59,527 frames,
    # 4 real cameras, unweighted DLT of all views, root-relative). Target: 27.5 mm (paper, Algebraic Full, SB).
    calibration:
      subject: S9
      seed: 0
      frames: 59527
      mean_2d_error_px: 4.18
      median_2d_error_px: 2.49
      correlated_fraction: 0.70
      tau_ms: 295
      lag5_acf: 0.50
      swap_events_per_s_per_view_unit: 0.066
      swap_frame_fraction: 0.027
      outlier_events_per_s_per_view_joint: 0.034
      outlier_frame_fraction: 0.010
      mpjpe_root_relative_mm: {avg: 27.4, all: 27.3}   # seed 1: avg 27.2
      mpjpe_per_action_mm: {Directions: 23.3, Eating: 18.0, Greeting: 50.8, Phoning: 20.4, Photo: 20.3,
                            Posing: 21.6, Purchases: 16.3, Sitting: 15.8, SittingDown: 56.4, Waiting: 49.0,
                            WalkDog: 21.0, WalkTogether: 21.8, Walking: 21.6}
  cpn-like@1:
    description: >-
      CPN-like 2D detector (worse than sb-like, gross failures spread over all actions). Same model as sb-like
      with a larger ordinary error and higher gross-failure rates everywhere.
    sigma_box: 0.0100
    correlated_fraction: 0.7
    tau_ms: 300
    occlusion_gain: 1.0
    joint_scale: *joint_scale
    capsules: *capsules
    swaps:
      units: *swap_units
      rate_per_s: 0.05
      mean_duration_ms: 400
      min_frames: 5
      proximity_box: 0.08
      proximity_floor: 0.2
    outliers:
      joints: [r_knee, r_ankle, l_knee, l_ankle, head, l_elbow, l_wrist, r_elbow, r_wrist]
      rate_per_s: 0.02
      mean_duration_ms: 300
      min_frames: 3
      distance_box: [0.12, 0.4]
      occlusion_weight: 3.0
    action_gross_factor: {}
    confidence:
      bias: 3.0
      error_slope: 1.2
      occlusion_slope: 1.0
      noise: 0.5
    modes:
      width_gain: 1.5
      swap_amplitude: 0.7
      proximity_amplitude: 0.6
      outlier_amplitude: 0.6
      second_sigma_scale: 1.5
    # Measured as for sb-like. Chosen target: about 35 mm (the paper's CPN rows: Adafuse Full 35.8 mm).
    calibration:
      subject: S9
      seed: 0
      frames: 59527
      mean_2d_error_px: 5.68
      median_2d_error_px: 4.14
      correlated_fraction: 0.70
      tau_ms: 297
      lag5_acf: 0.50
      swap_events_per_s_per_view_unit: 0.051
      swap_frame_fraction: 0.020
      outlier_events_per_s_per_view_joint: 0.019
      outlier_frame_fraction: 0.006
      mpjpe_root_relative_mm: {avg: 34.7, all: 34.5}   # seed 1: avg 35.0
      mpjpe_per_action_mm: {Directions: 40.1, Eating: 33.2, Greeting: 39.1, Phoning: 31.6, Photo: 34.3,
                            Posing: 38.8, Purchases: 32.7, Sitting: 31.6, SittingDown: 27.4, Waiting: 37.3,
                            WalkDog: 34.4, WalkTogether: 36.3, Walking: 34.5}

  sb-like@2:
    description: >-
      SimpleBaseline-like 2D detector on Human3.6M, version 2: the detector's answer is its heatmap. Errors as in
      version 1 (AR(1) + white ordinary error growing with occlusion and image speed; left/right swaps while limbs
      are close; outliers while occluded; rates scaled per action), but the keypoint is the decode of the
      rendered two-mode heatmap and the confidence its peak, whose amplitude is a noisy logistic function of
      occlusion, limb proximity, image speed and joint only. The second mode is the other hypothesis (partner
      limb, or the true joint during a swap) with a proximity-scaled ratio < 1 of the main amplitude, the same
      distribution with or without a swap; during an outlier, the true joint at a ratio drawn from outlier_ratio.
    model: 2
    sigma_box: 0.0057
    correlated_fraction: 0.7
    tau_ms: 300
    occlusion_gain: 1.0
    blur_box_per_s: 1.0
    blur_gain: 0.3
    joint_scale: *joint_scale
    capsules: *capsules
    swaps:
      units: *swap_units
      rate_per_s: 0.02
      mean_duration_ms: 400
      min_frames: 5
      proximity_box: 0.08
      proximity_floor: 0.2
    outliers:
      joints: [r_knee, r_ankle, l_knee, l_ankle, head, l_elbow, l_wrist, r_elbow, r_wrist]
      rate_per_s: 0.01
      mean_duration_ms: 300
      min_frames: 3
      distance_box: [0.12, 0.4]
      occlusion_weight: 3.0
    action_gross_factor: {Greeting: 14.5, SittingDown: 39.0, Waiting: 13.0}
    peak:
      bias: 2.5
      occlusion_slope: 1.5
      proximity_slope: 1.0
      blur_slope: 0.8
      joint_slope: 2.0
      noise: 0.5
      floor: 0.05
    modes:
      width_gain: 1.5
      second_sigma_scale: 1.5
      rival_ratio: 0.6
      max_ratio: 0.8
      outlier_ratio: [0.1, 0.6]
    # Measured by benchmarks/calibrate_noise.py --profile sb-like (seed 0, all 26 S9 sequences placed as
    # `dwbench prepare motion` places them, 59,527 frames, 4 real cameras, 64 px heatmaps cut at 3 sigma, GT
    # crops; keypoints = the decode of the rendered heatmaps), root-relative MPJPE, average of the action means.
    calibration:
      subject: S9
      seed: 0
      frames: 59527
      mean_2d_error_px: 4.30
      median_2d_error_px: 2.55
      gross_within_2sigma_fraction: 0.0043   # gross-failure joint-views whose keypoint is within 2 nominal sigma of the truth
      truth_mode_ratio_in_gross: {mean: 0.28, p90: 0.54}   # mode at the true joint / main mode
      correlated_fraction: 0.72
      tau_ms: 313
      lag5_acf: 0.52
      swap_events_per_s_per_view_unit: 0.035
      swap_frame_fraction: 0.015
      outlier_events_per_s_per_view_joint: 0.073
      outlier_frame_fraction: 0.023
      full_dlt_unweighted_mm: 27.49
      full_dlt_weighted_mm: 26.66
      sparse_k1_unweighted_mm: 29.95
      sparse_k1_weighted_mm: 29.33
      full_dlt_unweighted_per_action_mm: {Directions: 25.3, Eating: 18.1, Greeting: 49.8, Phoning: 18.1, Photo: 21.2, Posing: 21.4, Purchases: 17.8, Sitting: 13.6, SittingDown: 58.3, Waiting: 48.9, WalkDog: 20.5, WalkTogether: 21.3, Walking: 22.9}
  cpn-like@2:
    description: >-
      CPN-like 2D detector, version 2 (the model of sb-like@2 with a larger ordinary error and higher gross-failure
      rates spread over all actions).
    model: 2
    sigma_box: 0.0105
    correlated_fraction: 0.7
    tau_ms: 300
    occlusion_gain: 1.0
    blur_box_per_s: 1.0
    blur_gain: 0.3
    joint_scale: *joint_scale
    capsules: *capsules
    swaps:
      units: *swap_units
      rate_per_s: 0.05
      mean_duration_ms: 400
      min_frames: 5
      proximity_box: 0.08
      proximity_floor: 0.2
    outliers:
      joints: [r_knee, r_ankle, l_knee, l_ankle, head, l_elbow, l_wrist, r_elbow, r_wrist]
      rate_per_s: 0.02
      mean_duration_ms: 300
      min_frames: 3
      distance_box: [0.12, 0.4]
      occlusion_weight: 3.0
    action_gross_factor: {}
    peak:
      bias: 2.5
      occlusion_slope: 1.5
      proximity_slope: 1.0
      blur_slope: 0.8
      joint_slope: 2.0
      noise: 0.5
      floor: 0.05
    modes:
      width_gain: 1.5
      second_sigma_scale: 1.5
      rival_ratio: 0.6
      max_ratio: 0.8
      outlier_ratio: [0.1, 0.6]
    # Measured by benchmarks/calibrate_noise.py --profile cpn-like (seed 0, all 26 S9 sequences placed as
    # `dwbench prepare motion` places them, 59,527 frames, 4 real cameras, 64 px heatmaps cut at 3 sigma, GT
    # crops; keypoints = the decode of the rendered heatmaps), root-relative MPJPE, average of the action means.
    calibration:
      subject: S9
      seed: 0
      frames: 59527
      mean_2d_error_px: 5.99
      median_2d_error_px: 4.59
      gross_within_2sigma_fraction: 0.0228   # gross-failure joint-views whose keypoint is within 2 nominal sigma of the truth
      truth_mode_ratio_in_gross: {mean: 0.26, p90: 0.53}   # mode at the true joint / main mode
      correlated_fraction: 0.71
      tau_ms: 303
      lag5_acf: 0.51
      swap_events_per_s_per_view_unit: 0.018
      swap_frame_fraction: 0.007
      outlier_events_per_s_per_view_joint: 0.028
      outlier_frame_fraction: 0.008
      full_dlt_unweighted_mm: 35.22
      full_dlt_weighted_mm: 34.26
      sparse_k1_unweighted_mm: 36.86
      sparse_k1_weighted_mm: 35.99
      full_dlt_unweighted_per_action_mm: {Directions: 42.4, Eating: 31.9, Greeting: 40.0, Phoning: 32.9, Photo: 37.5, Posing: 36.5, Purchases: 31.7, Sitting: 27.6, SittingDown: 23.9, Waiting: 38.4, WalkDog: 36.5, WalkTogether: 38.5, Walking: 40.0}

  sb-systematic@1:
    description: >-
      sb-like@2 with a declared systematic share: every parameter and every random draw of sb-like@2 (`base`),
      and the ordinary error of each view, joint and coordinate split into sigma x (sqrt(share) x g + sqrt(1 -
      share) x noise), where noise is sb-like@2's unit-variance AR(1) + white draw and g is a deterministic,
      smooth function of what a detector sees: the joint, the view, and the 2D pose around the joint in its
      crop (the vectors from the joint to its context joints, in boxes). g is the same function for every
      subject, sequence and seed (its coefficients come from `detector_seed`, the detector's fixed "weights"),
      so a network can learn it from S1, S5-S8 and meet it again on S9. share 0 is sb-like@2 bit for bit (same
      draws, g multiplied by 0); gross failures (swaps, outliers) and the heatmap's shape are sb-like@2's.
      The keypoint is the decode of the rendered heatmap and the confidence its peak, as in sb-like@2.
    model: 2
    base: sb-like@2
    systematic:
      share: 0.5            # default of `synthetic:sb-systematic`; `,share=S` with S in [0, 1] selects another
      detector_seed: 0      # the detector's coefficients: fixed, independent of the user's seed
      # g = b[v, j] + sum_k W[v, j, k] sqrt(2) cos(Omega[j, k] . z + beta[j, k]), z = (uv[context] - uv[j]) / box.
      # Per coordinate, b carries `bias_fraction` of g's mean square (a fixed offset of random direction per view
      # and joint: a joint definition that differs from the mocap marker's, seen from that camera) and the
      # pose-dependent sum the rest (in expectation over the phases: limb directions and foreshortening pull the
      # answer toward the poses the detector was trained on).
      bias_fraction: 0.5
      features: 16          # K random Fourier features per joint
      length_scale_box: 0.15   # of Omega's spectrum: a context vector moving 0.15 box changes g by O(1)
      context:              # the joints whose image positions, relative to the joint's, g reads
        pelvis: [r_hip, l_hip, spine]
        r_hip: [pelvis, r_knee, l_hip]
        r_knee: [r_hip, r_ankle, pelvis]
        r_ankle: [r_knee, r_hip, l_ankle]
        l_hip: [pelvis, l_knee, r_hip]
        l_knee: [l_hip, l_ankle, pelvis]
        l_ankle: [l_knee, l_hip, r_ankle]
        spine: [pelvis, thorax, r_hip]
        thorax: [spine, neck_nose, l_shoulder]
        neck_nose: [thorax, head, r_shoulder]
        head: [neck_nose, thorax, l_shoulder]
        l_shoulder: [thorax, l_elbow, r_shoulder]
        l_elbow: [l_shoulder, l_wrist, thorax]
        l_wrist: [l_elbow, l_shoulder, thorax]
        r_shoulder: [thorax, r_elbow, l_shoulder]
        r_elbow: [r_shoulder, r_wrist, thorax]
        r_wrist: [r_elbow, r_shoulder, thorax]
    # Measured by benchmarks/calibrate_noise.py --profile sb-systematic --share 0.25 --share 0.5 --share 1 (seed 0,
    # all 26 S9 sequences placed as `dwbench prepare motion` places them, 59,527 frames, 4 real cameras, 64 px
    # heatmaps cut at 3 sigma, GT crops; keypoints = the decode of the rendered heatmaps), root-relative MPJPE,
    # average of the action means. No rescaling was needed: every share keeps sb-like@2's mean square, and the
    # unweighted Full DLT stays within 0.1 mm of sb-like@2's 27.49. share 0 is sb-like@2 itself (tested bit for
    # bit). `systematic_share_measured`: mean square of the systematic part over that of the ordinary error,
    # outside gross failures. `oracle_full_dlt_unweighted_mm`: the same detector with its systematic part removed
    # (the random part kept at its sqrt(1 - share) scale), what a perfect refiner of each single view could reach;
    # the gross failures (swaps, outliers) are not systematic and stay.
    calibration:
      subject: S9
      seed: 0
      frames: 59527
      swap_events_per_s_per_view_unit: 0.035
      outlier_events_per_s_per_view_joint: 0.073
      shares:
        0.25: {systematic_share_measured: 0.261, mean_2d_error_px: 4.32, median_2d_error_px: 2.57,
               correlated_fraction: 0.78, tau_ms: 493, full_dlt_unweighted_mm: 27.48, full_dlt_weighted_mm: 26.62,
               sparse_k1_unweighted_mm: 29.91, sparse_k1_weighted_mm: 29.28, oracle_full_dlt_unweighted_mm: 25.48}
        0.5: {systematic_share_measured: 0.515, mean_2d_error_px: 4.35, median_2d_error_px: 2.59,
              correlated_fraction: 0.85, tau_ms: 765, full_dlt_unweighted_mm: 27.40, full_dlt_weighted_mm: 26.59,
              sparse_k1_unweighted_mm: 29.88, sparse_k1_weighted_mm: 29.21, oracle_full_dlt_unweighted_mm: 23.12}
        1.0: {systematic_share_measured: 1.0, mean_2d_error_px: 4.44, median_2d_error_px: 2.71,
              correlated_fraction: 0.99, tau_ms: 2229, full_dlt_unweighted_mm: 27.49, full_dlt_weighted_mm: 26.64,
              sparse_k1_unweighted_mm: 30.10, sparse_k1_weighted_mm: 29.18, oracle_full_dlt_unweighted_mm: 13.84}
      full_dlt_unweighted_per_action_mm_share_0.5: {Directions: 25.1, Eating: 17.9, Greeting: 50.1, Phoning: 18.2,
                                                    Photo: 21.2, Posing: 21.3, Purchases: 17.8, Sitting: 13.6,
                                                    SittingDown: 58.3, Waiting: 48.9, WalkDog: 19.9,
                                                    WalkTogether: 21.2, Walking: 22.8}
      oracle_per_action_mm_share_0.5: {Directions: 20.3, Eating: 13.8, Greeting: 45.6, Phoning: 13.8, Photo: 16.6,
                                       Posing: 16.5, Purchases: 13.4, Sitting: 10.0, SittingDown: 56.1, Waiting: 44.8,
                                       WalkDog: 15.8, WalkTogether: 16.2, Walking: 17.6}
