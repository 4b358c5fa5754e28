# The whole-robot isolation sweep (issue 16): a constant force at a point drawn uniformly
# over a body's outer contact surface (config/robot.yaml's shapes: the base box, the links'
# capsules, link 7's tool), pushing along the inward normal, while the robot holds its pose
# as in observer_validation (Sect. VI.C.1). Every body in turn, 20 runs each; magnitude,
# duration, start and the sensor noise drawn per run.
/**:
  ros__parameters:
    campaign:
      name: isolation_sweep
      description: "Every body (base, link_1..link_7), points on the contact surfaces, inward forces of 2-20 N for 0.05-2 s, holding the pose"
      scenario: ../scenarios/observer_validation.yaml
      seed: 16
      runs: 160
      time_limit: 300.0             # [s wall] one run
      duration: 4.0                 # [s] simulated
      dispersions:
        contact:
          body: {cycle: [base, link_1, link_2, link_3, link_4, link_5, link_6, link_7]}
          magnitude: {uniform: [2.0, 20.0]}     # [N]
          duration: {uniform: [0.05, 2.0]}      # [s]
          start: {uniform: [1.0, 1.5]}          # [s]
        noise_seed: true
