# Test scenario (tests/test_capture.py): the capture's grasp held (HOLD) while a constant
# force pushes link 4 for 1 s, as the paper's observer validation pushes link 5 (Sect.
# VI.C.1): the isolation of an unexpected contact while the end effector holds 20 kg.
/**:
  ros__parameters:
    scenario:
      name: capture_push_link4
      description: "Holding a 20 kg target, a constant force on link 4 for 1 s"
      duration: 2.5
      seed: 7
      initial_state:
        joint_positions: [0.0, 0.6, 0.0, -1.2, 0.0, 0.6, 0.0]
      grasp:
        target:
          mass: 20.0
          inertia: [0.3, 0.3, 0.3]
          com: [0.0, 0.0, 0.2]
        close: 0.3
      external_forces:
        push:
          link: link_4
          point: [0.0, 0.06, 0.1]        # [m] on link 4's surface (radius 0.06 m) at mid-length
          force: [-3.0, -8.0, -4.0]      # [N] world: into the link
          start: 1.0
          duration: 1.0
      controller:
        initial_mode: HOLD
        reaction_enabled: false
