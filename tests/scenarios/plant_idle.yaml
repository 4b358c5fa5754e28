# Open-loop plant at rest for the live-inspection tests (long enough to be listened to).
/**:
  ros__parameters:
    scenario:
      name: plant_idle
      description: Plant alone, at rest, open loop
      duration: 600.0              # the fixture stops it; long enough for a slow machine
      seed: 1
      open_loop: true
      initial_state:
        joint_positions: [0.0, 0.6, 0.0, -1.2, 0.0, 0.6, 0.0]
