# A node killed mid-run (ours, beyond the paper; issue 8): the attitude EKF SIGKILLs itself at
# t = 1 s. Through `freeflyer launch` the launcher notices the dead node, stops the others and
# exits 1 naming it; the recorder, stopped last with SIGINT, leaves a finalized bag holding every
# message up to the crash. With the nodes started alone (no launcher) the rest of the graph
# degrades: the estimators' consumers report stale inputs, the controller goes SAFE and answers
# the clock itself, the allocator commands zero, and the plant runs the scenario to its end.
/**:
  ros__parameters:
    scenario:
      name: fault_node_crash
      description: "The attitude EKF is killed (SIGKILL) at t = 1 s; hold pose, no obstacle"
      duration: 2.0
      seed: 12
      initial_state:
        joint_positions: [0.0, 0.6, 0.0, -1.2, 0.0, 0.6, 0.0]
      controller:
        initial_mode: HOLD
        reaction_enabled: true
      faults:
        ekf_crash:
          type: node_crash
          node: attitude_ekf
          start: 1.0
