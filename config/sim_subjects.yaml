# Virtual wearers of the HEXO simulator (hexo_sim_node) and the simulated exoskeleton's physics.
#
# A subject lists only what differs from a healthy normative adult (defaults and units:
# src/hexo_sim_node/hexo_sim_node/subjects.py, SubjectProfile). Angles rad, lengths m, masses kg,
# times s, speeds m/s. speed_schedule: [[t_s, speed_m_s], ...], linear in between, held after
# the last point. The train_* subjects resemble the paper's Table 2 subjects 1-3 (the offline
# learning set); the new_* subjects differ from them the way subjects 4-6 did, some more so.

subjects:
  normative:
    description: "Textbook adult, no individual signature, no variability (tests and reference)."
    signature_rad: 0.0
    stride_time_cv: 0.0
    amplitude_cv: 0.0
    shape_noise_rad: 0.0
    speed_schedule: [[0.0, 1.2]]

  train_1:
    description: "Training subject like Table 2 subject 1 (male, 24 y, 172 cm, 66 kg), comfortable treadmill speed."
    age_years: 24
    height_m: 1.72
    weight_kg: 66.0
    speed_schedule: [[0.0, 1.15]]
    hip_gain: 1.03
    knee_gain: 0.98
    signature_seed: 1
  train_2:
    description: "Training subject like Table 2 subject 2 (male, 23 y, 180 cm, 61 kg)."
    age_years: 23
    height_m: 1.80
    weight_kg: 61.0
    speed_schedule: [[0.0, 1.25]]
    hip_gain: 0.97
    knee_gain: 1.03
    hip_offset_rad: 0.02
    signature_seed: 2
  train_3:
    description: "Training subject like Table 2 subject 3 (male, 24 y, 176 cm, 72.5 kg)."
    age_years: 24
    height_m: 1.76
    weight_kg: 72.5
    speed_schedule: [[0.0, 1.2]]
    knee_loading_gain: 1.1
    hip_offset_rad: -0.02
    signature_seed: 3

  new_tall:
    description: "New subject like Table 2 subject 4 (male, 23 y, 187 cm, 70 kg): taller, slightly faster."
    age_years: 23
    height_m: 1.87
    weight_kg: 70.0
    speed_schedule: [[0.0, 1.35]]
    hip_gain: 0.98
    knee_gain: 1.1
    knee_loading_gain: 1.3
    hip_offset_rad: -0.04
    signature_seed: 4
  new_short_light:
    description: "Unlike the training subjects: short and light (female, 24 y, 155 cm, 48 kg), quicker shorter steps, larger hip range, less knee flexion, more upright."
    sex: female
    age_years: 24
    height_m: 1.55
    weight_kg: 48.0
    speed_schedule: [[0.0, 1.05]]
    cadence_scale: 1.06
    hip_gain: 1.15
    knee_gain: 0.84
    knee_loading_gain: 0.7
    hip_offset_rad: 0.09
    knee_offset_rad: -0.02
    signature_rad: 0.05
    signature_seed: 5
  new_older_unstable:
    description: "Older subject with unstable gait (male, 68 y, 179 cm, 78 kg; Table 2 subject 6 was 45 y): slower, longer stance, smaller ranges, large step-to-step variability and occasional irregular steps."
    age_years: 68
    height_m: 1.79
    weight_kg: 78.0
    speed_schedule: [[0.0, 0.95]]
    hip_gain: 0.9
    knee_gain: 0.84
    knee_loading_gain: 0.8
    hip_offset_rad: 0.07
    knee_offset_rad: 0.04
    stance_offset: 0.025
    signature_rad: 0.04
    signature_seed: 6
    stride_time_cv: 0.045
    amplitude_cv: 0.06
    shape_noise_rad: 0.025
    irregular_step_prob: 0.08
    step_asymmetry: 0.04
  new_speed_changes:
    description: "Changes speed several times (like the paper's Fig. 9): steady, slower, longer strides, then faster, then settles (male, 30 y, 175 cm, 74 kg)."
    age_years: 30
    height_m: 1.75
    weight_kg: 74.0
    speed_schedule: [[0.0, 1.2], [8.0, 1.2], [10.0, 0.9], [18.0, 0.9], [20.0, 1.3], [26.0, 1.3], [29.0, 1.6], [38.0, 1.6], [40.0, 1.2]]
    hip_gain: 1.02
    signature_seed: 7
    stride_time_cv: 0.02

# The simulated HEXO (exoskeleton.py). Joint order everywhere: left hip, left knee, right hip,
# right knee. Gear ratios from the paper (section 3.2.1).
exoskeleton:
  #: Interaction stiffness / damping between the exoskeleton's reference and the limb
  #: (the torque sensor reads stiffness * (ref - q) + damping * (ref_vel - q_vel)).
  stiffness_nm_per_rad: [60.0, 45.0, 60.0, 45.0]
  damping_nms_per_rad: [1.0, 0.6, 1.0, 0.6]
  #: Assist mode: fraction of the way the limb is pulled from the wearer's own angle toward
  #: the reference (0 = zero-force, 1 = pure position control).
  assist_fraction: 0.3
  gear_ratio: [100.0, 80.0, 100.0, 80.0]
  #: Quadrature-decoded encoder counts per motor revolution.
  encoder_counts_per_rev: 4096
  #: A joint without a fresh reference for this long is reported as timed out (torque 0).
  command_timeout_s: 0.05
  battery_voltage_v: 48.0
  temperature_c: 35.0
  #: Sensor noise (1 sigma), multiplied by the simulator's noise_scale parameter.
  noise:
    encoder_velocity_rad_s: 0.005
    torque_nm: 0.15
    torque_bias_nm: 0.05
    imu_acc_m_s2: 0.03
    imu_gyro_rad_s: 0.003
    fts_force_n: 0.5
    fts_torque_nm: 0.02
    shoe_n: 2.0
    #: per-sensor calibration error of the shoes, drawn once per run: gain (relative) and offset (N)
    shoe_gain_cv: 0.05
    shoe_offset_n: 3.0
