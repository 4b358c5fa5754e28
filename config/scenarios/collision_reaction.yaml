# The paper's collision-handling scenario (Sect. VI.C.2, Figs. 5-11), reaction on: detect, isolate, escape (Eq. 35, 59-61), hold.
# The coordinated controller holds the CoM and the attitude and moves the end
# effector along +y on a trapezoidal velocity profile; link 5 meets a small
# obstacle (a 3 cm sphere beside its midsection, ours: the paper's Fig. 5 gives
# no dimensions). All sensor noise and actuator non-idealities are on.
/**:
  ros__parameters:
    scenario:
      name: collision_reaction
      description: "Link 5 hits an obstacle during the nominal manoeuvre; reaction on: detect, isolate, escape (Eq. 35, 59-61), hold"
      duration: 16.0
      seed: 2
      initial_state:
        joint_positions: [0.0, 0.6, 0.0, -1.2, 0.0, 0.6, 0.0]
      obstacles:
        pole:
          type: sphere
          center: [0.51, 0.22, 1.06]   # [m] world: beside link 5's midsection, on the +y side
          radius: 0.03
          stiffness: 5000.0            # [N/m] (ours)
          damping: 50.0                # [N s/m] (ours)
      controller:
        initial_mode: NOMINAL
        reaction_enabled: true
        manoeuvre:                     # the end effector along +y (Sect. VI.C.2)
          axis: [0.0, 1.0, 0.0]
          distance: 0.3                # [m] (ours)
          peak_speed: 0.05             # [m/s] (ours)
          acceleration: 0.05           # [m/s^2] (ours)
          start: 0.5                   # [s]
