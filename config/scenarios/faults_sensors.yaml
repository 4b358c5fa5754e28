# Sensor faults during the nominal manoeuvre (ours, beyond the paper; issue 8): no obstacle, so
# every contact the observer would report is false. The first fault (a stuck encoder while
# joint 3 moves) sends the controller to SAFE, which it keeps (no mode request comes); the
# later faults happen in SAFE and must each be flagged by the observer, never read as a
# contact. Windows do not overlap where they would hide each other.
/**:
  ros__parameters:
    scenario:
      name: faults_sensors
      description: "Stuck encoder, IMU, VSCMG and joint-sensor dropouts, star tracker and camera dropouts, encoder bias jump; no obstacle"
      duration: 4.2
      seed: 11
      initial_state:
        joint_positions: [0.0, 0.6, 0.0, -1.2, 0.0, 0.6, 0.0]
      controller:
        initial_mode: NOMINAL
        reaction_enabled: true
        manoeuvre:                     # as collision_reaction.yaml
          axis: [0.0, 1.0, 0.0]
          distance: 0.3                # [m]
          peak_speed: 0.05             # [m/s]
          acceleration: 0.05           # [m/s^2]
          start: 0.5                   # [s]
      faults:
        encoder_3_stuck:               # joint 3 turns at ~0.06 rad/s then: seen in ~40 ms
          type: encoder_stuck
          joint: joint_3
          start: 1.2
          duration: 0.5
        imu_out:
          type: sensor_dropout
          sensor: imu
          start: 2.0
          duration: 0.2
        star_tracker_out:              # 3 Hz: the samples at 2.0, 2.335, 2.67, 3.0 s
          type: sensor_dropout
          sensor: star_tracker
          start: 2.0
          duration: 1.1
        camera_out:
          type: sensor_dropout
          sensor: camera
          start: 2.0
          duration: 1.1
        vscmg_out:
          type: sensor_dropout
          sensor: vscmg
          start: 2.5
          duration: 0.2
        joint_sensors_out:
          type: sensor_dropout
          sensor: joint_states
          start: 3.0
          duration: 0.1
        encoder_5_bias:                # a 0.05 rad jump, then a constant (undetectable) bias
          type: encoder_bias
          joint: joint_5
          bias: 0.05
          start: 3.6
