# The paper's observer validation (Sect. VI.C.1, Fig. 4): the robot keeps its initial
# CoM position, attitude and arm configuration with the controller of Eq. 35; at
# t = 1.5 s a constant force [-4, -10, -6] N acts for 1 s at the midsection of link 5.
# All sensor noise and actuator non-idealities are on.
/**:
  ros__parameters:
    scenario:
      name: observer_validation
      description: Constant force on link 5 while holding the pose (Sect. VI.C.1)
      duration: 4.0
      seed: 1
      initial_state:
        joint_positions: [0.0, 0.6, 0.0, -1.2, 0.0, 0.6, 0.0]
      external_forces:
        push:
          link: link_5
          # On link 5's surface (radius 0.05 m) at mid-length (0.095 m), where the
          # force points into the link (computed for the initial configuration).
          point: [-0.02798, 0.04144, 0.095]
          force: [-4.0, -10.0, -6.0]      # [N] world
          start: 1.5
          duration: 1.0
      controller:
        initial_mode: HOLD               # keep the initial pose (Eq. 35)
        reaction_enabled: false          # validation of the observer only
