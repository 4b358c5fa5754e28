# Beyond the paper (Sect. VII): the end effector grasps a 20 kg target, carries it and
# lets it go, with no unexpected contact: the planned contact alone, for false alarms.
# The wrist F/T sensor's wrench enters the observer's residuals (Eq. 20a-c), so neither
# the grasp (t = 0.5 s), the manoeuvre with the target, nor the release (t = 3.5 s) may
# be detected. All sensor noise and actuator non-idealities are on.
/**:
  ros__parameters:
    scenario:
      name: capture_no_collision
      description: "Grasp a 20 kg target, carry it 0.1 m, release it; no unexpected contact (false alarms)"
      duration: 4.0
      seed: 5
      initial_state:
        joint_positions: [0.0, 0.6, 0.0, -1.2, 0.0, 0.6, 0.0]
      grasp:
        target:                        # ours: a 0.3 m cube of 20 kg
          mass: 20.0                   # [kg]
          inertia: [0.3, 0.3, 0.3]     # [kg m^2] principal, about its CoM
          com: [0.0, 0.0, 0.2]         # [m] its CoM in ee at t = 0 (beyond the tool tip)
        close: 0.5                     # [s] the gripper closes
        open: 3.5                      # [s] and opens
      controller:
        initial_mode: NOMINAL
        reaction_enabled: true
        manoeuvre:                     # the end effector with the target along +y
          axis: [0.0, 1.0, 0.0]
          distance: 0.1                # [m]
          peak_speed: 0.05             # [m/s]
          acceleration: 0.05           # [m/s^2]
          start: 1.0                   # [s]
