# Closed-loop plant for the lockstep tests: a short run with a scripted push.
/**:
  ros__parameters:
    scenario:
      name: lockstep_short
      description: Plant in lockstep with a test-side command publisher
      duration: 0.5
      seed: 3
      open_loop: false
      initial_state:
        joint_positions: [0.0, 0.6, 0.0, -1.2, 0.0, 0.6, 0.0]
        joint_velocities: [0.2, 0.0, -0.1, 0.0, 0.0, 0.0, 0.0]
      external_forces:
        push:
          link: link_5
          point: [0.05, 0.0, 0.095]
          force: [-4.0, -10.0, -6.0]
          start: 0.1
          duration: 0.2
