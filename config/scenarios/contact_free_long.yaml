# 30 s without contact, all noise on, the arm moving most of the time (a slow, long
# end-effector manoeuvre): no false alarm of the observer (Eq. 22 thresholds), and the
# estimators follow the truth within their covariance. Ours (the paper has no such run).
/**:
  ros__parameters:
    scenario:
      name: contact_free_long
      description: "30 s contact-free, slow 0.5 m end-effector manoeuvre: false alarms and estimation"
      duration: 30.0
      seed: 11
      initial_state:
        joint_positions: [0.0, 0.6, 0.0, -1.2, 0.0, 0.6, 0.0]
      controller:
        initial_mode: NOMINAL
        reaction_enabled: true
        manoeuvre:
          axis: [0.0, 1.0, 0.0]
          distance: 0.5                # [m]
          peak_speed: 0.025            # [m/s]: moving from 0.5 s to about 21 s
          acceleration: 0.02           # [m/s^2]
          start: 0.5                   # [s]
