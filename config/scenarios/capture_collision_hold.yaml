# Beyond the paper (Sect. VII): an unexpected collision while the end effector holds a
# planned contact. The end effector grasps a 20 kg target (t = 8.5 s) and carries it along
# +y; link 4 meets a small obstacle on its way. The wrist F/T sensor's wrench enters the
# observer's residuals (Eq. 20a-c), so only the unexpected contact is detected and isolated.
# Reaction hold_ee: the base and the CoM escape from the isolated force while the end
# effector keeps its pose with the target (the arm's redundancy, Sect. VII).
# All sensor noise and actuator non-idealities are on. The robot first holds its pose for
# 8.5 s, as it would approach a target with its navigation converged: the velocity KF's
# accelerometer bias and the camera's correlated error (Eq. 77) need seconds, and the base
# position estimate is what holds the end effector in the target's frame.
/**:
  ros__parameters:
    scenario:
      name: capture_collision_hold
      description: "Holding a 20 kg target, link 4 hits an obstacle; reaction hold_ee: the base escapes, the end effector keeps its pose"
      duration: 14.5
      seed: 6
      initial_state:
        joint_positions: [0.0, 0.6, 0.0, -1.2, 0.0, 0.6, 0.0]
      grasp:
        target:                        # ours: a 0.3 m cube of 20 kg
          mass: 20.0                   # [kg]
          inertia: [0.3, 0.3, 0.3]     # [kg m^2] principal, about its CoM
          com: [0.0, 0.0, 0.2]         # [m] its CoM in ee at t = 0 (beyond the tool tip)
        close: 8.5                     # [s] the gripper closes (ours: after the navigation converged)
      obstacles:
        post:
          type: sphere
          center: [0.32, 0.11, 1.11]   # [m] world: beside link 4's midsection, on the +y side
          radius: 0.03
          stiffness: 5000.0            # [N/m] (ours, as collision_reaction)
          damping: 50.0                # [N s/m]
      controller:
        initial_mode: NOMINAL
        reaction_enabled: true
        grasp_reaction: hold_ee        # release | hold_ee (also /control/mode_request HOLD_EE)
        manoeuvre:                     # the end effector with the target along +y
          axis: [0.0, 1.0, 0.0]
          distance: 0.2                # [m]
          peak_speed: 0.05             # [m/s]
          acceleration: 0.05           # [m/s^2]
          start: 8.8                   # [s]
