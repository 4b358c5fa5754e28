# The paper's collision (Sect. VI.C.2) dispersed: the obstacle beside link 5 moved by up to
# 2 cm per axis, the end-effector manoeuvre's distance and speed drawn, the sensor noise
# drawn; the reaction on and off in turn, so that the peak force and the impulse of the two
# are compared over the same dispersions.
/**:
  ros__parameters:
    campaign:
      name: reaction_dispersion
      description: "collision_reaction with the obstacle and the manoeuvre dispersed, reaction on against off"
      scenario: ../scenarios/collision_reaction.yaml
      seed: 17
      runs: 40
      time_limit: 600.0             # [s wall] one run
      dispersions:
        obstacles:
          pole: {offset: [0.02, 0.02, 0.02]}    # [m] +- on the sphere's centre
        manoeuvre:
          distance: {uniform: [0.25, 0.35]}     # [m]
          peak_speed: {uniform: [0.04, 0.06]}   # [m/s]
        noise_seed: true
        reaction: {cycle: [true, false]}
