# Estimators (Sect. VI.B): the base-velocity Kalman filter (Eq. 75-76) and the
# attitude MEKF (the paper's "EKF for quaternions", ref. [45]).
# The sensor noise model is NOT repeated here: both filters take sigma_omega,
# sigma_b_omega, sigma_a, sigma_ba, b_omega,0, b_a,0, sigma_Phi, sigma_p_bt,
# the 3 Hz rates and the Eq. 77 correlation times from config/sensors.yaml
# (Table 3). Every value below is ours: how the filters treat what the paper's
# filters leave out, and their tuning.
/**/velocity_kf:
  ros__parameters:
    velocity_kf:
      estimate_accel_bias: true       # ours, beyond the paper's [p_bt, v_b]: augment with b_a (Table 3 b_a,0 = 0.003 m/s^2)
      camera_noise: augment           # Eq. 77 error: augment (state, exact) | inflate (R x (1+K)/(1-K)) | white (R = sigma^2)
      measurement_noise_floor: 1.0e-4 # [m] white noise under the augmented Eq. 77 error (2 % of sigma_p_bt)
      initial_velocity_sigma: 0.05    # [m/s] sigma of v_b = 0 at initialisation (a slow approach)
      accel_bias_prior: [0.003012, 0.003014, -0.003216]   # [m/s^2] b_a at initialisation (freeflyer calibrate-accel-bias); 0: cold
      accel_bias_prior_sigma: 0.0003753   # [m/s^2] its sigma per axis (cold: rms(b_a,0) of Table 3)
      process_noise_scale: 1.0        # factor on the Table 3 densities in Q (1 = the sensors as modelled)
      gate_probability: 0.9999        # chi-square gate on the 3-dof innovation (threshold 21.1)
      max_consecutive_rejections: 9   # 3 s of rejected samples, then the next one re-initialises p_bt
      max_angular_rate: 3.0           # [rad/s] an IMU sample beyond this (any axis) is a fault: skipped
      max_specific_force: 5.0         # [m/s^2] (all 12 thrusters give 0.3; a stiff contact a few)

/**/attitude_ekf:
  ros__parameters:
    attitude_ekf:
      star_tracker_noise: augment     # Eq. 77 error: augment (state, exact) | inflate | white
      measurement_noise_floor: 1.0e-6 # [rad] white noise under the augmented Eq. 77 error (1 % of sigma_Phi)
      bias_prior_scale: 1.0           # prior sigma of each b_omega component = scale x rms(b_omega,0)
      process_noise_scale: 1.0        # factor on sigma_omega, sigma_b_omega in Q
      gate_probability: 0.9999        # chi-square gate on the 3-dof innovation
      max_consecutive_rejections: 9   # 3 s of rejected samples, then the next one re-initialises q
      max_angular_rate: 3.0           # [rad/s] a gyro sample beyond this (any axis) is a fault: skipped
