# Spacecraft actuators: 12 thrusters (PWM) and 4 VSCMGs in a pyramid.
# Characteristics: the paper's Table 2. Positions, directions, the pyramid skew
# angle, the wheel speed, servo and limits are ours (README, "Values that are ours").
/**:
  ros__parameters:
    actuators:
      thrusters:
        f_max: 4.0                  # [N] Table 2
        pwm_period: 0.05            # [s] Table 2
        valve_delay: 0.008          # [s] Table 2 (opening and closing)
        tau_rise: 0.0015            # [s] Table 2, first-order rise
        tau_fall: 0.003             # [s] Table 2, first-order fall
        min_on_time: 0.004          # [s] dead-zone: shorter pulses are not fired (ours)
        # 12 thrusters in pairs: each pair gives a pure force through the base CoM
        # (ours; the paper's Fig. 3 is not in the text). position [m] in base,
        # direction = unit force on the spacecraft, in base.
        units:
          thruster_1:  {position: [-0.6, 0.4, 0.0],  direction: [1.0, 0.0, 0.0]}
          thruster_2:  {position: [-0.6, -0.4, 0.0], direction: [1.0, 0.0, 0.0]}
          thruster_3:  {position: [0.6, 0.4, 0.0],   direction: [-1.0, 0.0, 0.0]}
          thruster_4:  {position: [0.6, -0.4, 0.0],  direction: [-1.0, 0.0, 0.0]}
          thruster_5:  {position: [0.0, -0.6, 0.4],  direction: [0.0, 1.0, 0.0]}
          thruster_6:  {position: [0.0, -0.6, -0.4], direction: [0.0, 1.0, 0.0]}
          thruster_7:  {position: [0.0, 0.6, 0.4],   direction: [0.0, -1.0, 0.0]}
          thruster_8:  {position: [0.0, 0.6, -0.4],  direction: [0.0, -1.0, 0.0]}
          thruster_9:  {position: [0.4, 0.0, -0.6],  direction: [0.0, 0.0, 1.0]}
          thruster_10: {position: [-0.4, 0.0, -0.6], direction: [0.0, 0.0, 1.0]}
          thruster_11: {position: [0.4, 0.0, 0.6],   direction: [0.0, 0.0, -1.0]}
          thruster_12: {position: [-0.4, 0.0, 0.6],  direction: [0.0, 0.0, -1.0]}
      vscmg:
        count: 4
        skew_angle_deg: 54.74       # pyramid: angle between each gimbal axis and the base +z axis (ours)
        mount_radius: 0.3           # [m] distance of each unit from the base z axis (ours; their mass is in the base)
        wheel_inertia: [0.042, 0.024, 0.024]          # I_ws, I_wt, I_wg [kg m^2], Table 2
        gimbal_wheel_inertia: [0.093, 0.054, 0.054]   # I_gs, I_gt, I_gg = I_cs, I_ct, I_cg [kg m^2], Table 2
        nominal_wheel_speed: 150.0  # [rad/s] initial wheel speed relative to the gimbal (ours)
        gimbal_servo_time_constant: 0.01   # [s] first-order gimbal-rate servo (ours)
        max_gimbal_rate: 1.5        # [rad/s] command saturation (ours)
        max_wheel_acceleration: 20.0       # [rad/s^2] command saturation (ours)
