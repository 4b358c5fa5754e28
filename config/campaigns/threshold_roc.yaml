# Detection thresholds swept (Eq. 22: both threshold vectors of config/observer.yaml times a
# scale) against weak contacts (1-8 N on a random body, inward, for 0.1-1 s) while holding
# the pose, with the sensor noise and the initial configuration drawn per run: the ROC curve
# of detection against false alarms in report.md.
/**:
  ros__parameters:
    campaign:
      name: threshold_roc
      description: "Thresholds times 0.25-2 against weak contacts (1-8 N) on random bodies: detection against false alarms"
      scenario: ../scenarios/observer_validation.yaml
      seed: 22
      runs: 96
      time_limit: 300.0             # [s wall] one run
      duration: 4.0                 # [s] simulated
      dispersions:
        contact:
          body: {choice: [base, link_1, link_2, link_3, link_4, link_5, link_6, link_7]}
          magnitude: {uniform: [1.0, 8.0]}      # [N]
          duration: {uniform: [0.1, 1.0]}       # [s]
          start: {uniform: [1.0, 2.5]}          # [s]
        noise_seed: true
        joint_offset: 0.1           # [rad] +- on each initial joint position
        observer:
          threshold_scale: {cycle: [0.25, 0.5, 0.75, 1.0, 1.5, 2.0]}
