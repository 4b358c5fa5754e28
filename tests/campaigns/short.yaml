# The campaign tests' campaign (tests/test_campaign.py): 8 runs of 0.8 s holding the pose,
# a 8-12 N inward force for 0.3-0.4 s on one of four bodies in turn; noise, configuration,
# thresholds and reaction dispersed so that every input kind and every figure is exercised.
/**:
  ros__parameters:
    campaign:
      name: short
      description: "Test campaign: 8 short runs, every kind of dispersion"
      scenario: ../../config/scenarios/observer_validation.yaml
      seed: 5
      runs: 8
      time_limit: 120.0
      duration: 0.8
      dispersions:
        contact:
          body: {cycle: [link_5, link_4, base, link_7]}
          magnitude: {uniform: [8.0, 12.0]}
          duration: {uniform: [0.3, 0.4]}
          start: {uniform: [0.3, 0.35]}
          tilt_deg: {uniform: [0.0, 20.0]}
        noise_seed: true
        joint_offset: 0.05
        observer:
          threshold_scale: {cycle: [1.0, 1.0, 2.0, 2.0]}
          k_tau: {choice: [18.0, 20.0]}
        reaction: {choice: [true, false]}
