# A small campaign to try the command (a minute or two on two workers): forces on links 4
# and 5 in turn, the noise, the initial configuration and the observer's K_m drawn.
/**:
  ros__parameters:
    campaign:
      name: example_small
      description: "8 short runs: inward forces of 5-15 N on link 4 or 5, noise, configuration and K_m dispersed"
      scenario: ../scenarios/observer_validation.yaml
      seed: 1
      runs: 8
      time_limit: 120.0             # [s wall] one run
      duration: 2.5                 # [s] simulated
      dispersions:
        contact:
          body: {cycle: [link_4, link_5]}
          magnitude: {uniform: [5.0, 15.0]}     # [N]
          duration: {uniform: [0.5, 1.0]}       # [s]
          start: {uniform: [1.0, 1.2]}          # [s]
        noise_seed: true
        joint_offset: 0.05          # [rad]
        observer:
          k_m: {uniform: [15.0, 25.0]}          # [1/s]
