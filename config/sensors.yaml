# Sensor models (Sect. VI.B). Standard deviations and biases: the paper's Table 3,
# converted to SI; rates from the text. The Eq. 77 correlation times are ours.
/**:
  ros__parameters:
    sensors:
      seed_offset: 0                # added to the scenario seed for the sensor streams
      rate: 200.0                   # [Hz] IMU, encoders, joint velocities, torque sensors, tachometers
      gyro:                         # Eq. 74
        sigma_noise: 3.16e-7        # [rad/s^(1/2)]  sigma_omega = 0.316 urad/s^(1/2)
        sigma_bias: 3.162e-10       # [rad/s^(3/2)]  sigma_b_omega = 3.162e-4 urad/s^(3/2)
        bias_initial: [4.7222e-7, -4.7222e-7, 4.7222e-7]   # [rad/s] b_omega,0 = 0.0017 rad/h on each axis (signs ours)
      accelerometer:                # Eq. 74 applied to the accelerometer
        sigma_noise: 9.81e-5        # [m/s^(3/2)]
        sigma_bias: 6.0e-5          # [m/s^(5/2)]
        bias_initial: [0.003, 0.003, -0.003]   # [m/s^2] b_a,0 on each axis (signs ours)
      star_tracker:                 # Eq. 77 on the Euler angles
        rate: 3.0                   # [Hz]
        sigma: 1.04e-4              # [rad]
        correlation_time: 1.0       # [s] T in Eq. 77 (ours)
      camera:                       # Eq. 77 on p_bt
        rate: 3.0                   # [Hz]
        sigma: 0.005                # [m]
        correlation_time: 1.0       # [s] T in Eq. 77 (ours)
      encoders:
        sigma: 5.0e-5               # [rad]
      joint_velocity:
        sigma: 1.0e-4               # [rad/s]
      joint_torque:
        sigma: 0.2                  # [Nm] uniform noise with this standard deviation
      tachometers:                  # VSCMG gimbal and wheel encoders and tachometers (ours)
        sigma_gimbal_angle: 1.0e-5  # [rad]
        sigma_gimbal_rate: 1.0e-4   # [rad/s]
        sigma_wheel_angle: 1.0e-3   # [rad]
        sigma_wheel_speed: 1.0e-3   # [rad/s]
      wrist_ft:                     # wrist force/torque sensor, frame ee, every tick (ours: ATI-class)
        sigma_force: 0.05           # [N] white noise per sample
        sigma_torque: 0.002         # [N m] white noise per sample
        sigma_bias_force: 0.002     # [N/s^(1/2)] slow bias: random-walk density
        sigma_bias_torque: 1.0e-4   # [N m/s^(1/2)]
        bias_initial_force: [0.02, -0.01, 0.015]      # [N] bias at t = 0
        bias_initial_torque: [0.001, -0.0005, 0.001]  # [N m]
