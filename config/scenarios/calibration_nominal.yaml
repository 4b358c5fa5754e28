# Threshold calibration run (freeflyer calibrate-thresholds): the nominal manoeuvre of
# collision_reaction.yaml (Sect. VI.C.2) without the obstacle, so nothing touches the robot
# while the arm moves and the thrusters and VSCMGs work. All sensor noise and actuator
# non-idealities are on; the seed differs from the collision runs' (ours) so the thresholds
# are not tuned on the noise they are then judged on.
/**:
  ros__parameters:
    scenario:
      name: calibration_nominal
      description: "Nominal manoeuvre of collision_reaction without the obstacle: contact-free residuals for the Eq. 22 thresholds"
      duration: 16.0
      seed: 7
      initial_state:
        joint_positions: [0.0, 0.6, 0.0, -1.2, 0.0, 0.6, 0.0]
      controller:
        initial_mode: NOMINAL
        reaction_enabled: true
        manoeuvre:                     # as collision_reaction.yaml
          axis: [0.0, 1.0, 0.0]
          distance: 0.3                # [m] (ours)
          peak_speed: 0.05             # [m/s] (ours)
          acceleration: 0.05           # [m/s^2] (ours)
          start: 0.5                   # [s]
