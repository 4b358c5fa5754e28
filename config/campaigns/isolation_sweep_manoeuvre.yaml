# The whole-robot isolation sweep during the nominal manoeuvre (issue 16): as
# isolation_sweep.yaml (a constant force at a point drawn over a body's outer contact surface,
# pushing along the inward normal, every body in turn, 20 runs each), while the end effector
# moves 0.3 m along +y as in collision_reaction (calibration_nominal: the manoeuvre from 0.5 s,
# no obstacle), the reaction off so that the manoeuvre goes on through the contact.
/**:
  ros__parameters:
    campaign:
      name: isolation_sweep_manoeuvre
      description: "Every body (base, link_1..link_7), points on the contact surfaces, inward forces of 2-20 N for 0.05-2 s, during the nominal manoeuvre (reaction off)"
      scenario: ../scenarios/calibration_nominal.yaml
      seed: 26
      runs: 160
      time_limit: 300.0             # [s wall] one run
      duration: 6.5                 # [s] simulated: the manoeuvre runs from 0.5 s to about 7 s
      dispersions:
        contact:
          body: {cycle: [base, link_1, link_2, link_3, link_4, link_5, link_6, link_7]}
          magnitude: {uniform: [2.0, 20.0]}     # [N]
          duration: {uniform: [0.05, 2.0]}      # [s]
          start: {uniform: [1.5, 4.0]}          # [s] the arm moving
        noise_seed: true
        reaction: {choice: [false]}
