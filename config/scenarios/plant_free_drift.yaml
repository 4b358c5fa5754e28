# Plant alone, open loop (no flight software): the robot drifts with its arm
# swinging, a scripted push on link 5 and link 3 brushing a wall. Used by the
# demo until the whole graph exists, and by the plant tests.
/**:
  ros__parameters:
    scenario:
      name: plant_free_drift
      description: Open-loop plant, scripted force on link 5, arm swinging into a wall
      duration: 3.0                # [s]
      seed: 1
      open_loop: true              # no actuator commands expected
      initial_state:
        base_position: [0.0, 0.0, 0.0]
        base_orientation: [0.0, 0.0, 0.0, 1.0]     # x, y, z, w
        joint_positions: [0.0, 0.6, 0.0, -1.2, 0.0, 0.6, 0.0]
        joint_velocities: [0.8, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
      obstacles:
        wall:
          type: plane
          point: [0.0, 0.68, 0.0]   # [m] world
          normal: [0.0, -1.0, 0.0]  # solid for y > 0.68
          stiffness: 5000.0         # [N/m] (ours)
          damping: 50.0             # [N s/m] (ours)
      external_forces:
        push:
          link: link_5
          point: [-0.02798, 0.04144, 0.095]   # [m] link 5 surface at mid-length where the force pushes in
          force: [-4.0, -10.0, -6.0]  # [N] world
          start: 0.5
          duration: 1.0
