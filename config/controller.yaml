# Mode-switching controller (freeflyer-controller), Sect. V and VI.A.
/**/controller:
  ros__parameters:
    controller:
      reaction:                   # Eq. 35, the paper's gains (Sect. VI.A)
        k_c: 100.0                # [N/m]
        d_c: 250.0                # [N s/m]
        k_eps: 750.0              # [N m/rad]
        d_omega: 300.0            # [N m s/rad]
        k_q: [70.0, 70.0, 70.0, 70.0, 1.0, 1.0, 0.2]      # [N m/rad]
        d_q: [10.5, 10.5, 10.5, 10.5, 0.7, 0.7, 0.04]     # [N m s/rad]
      nominal:                    # coordinated controller (ref. [29]); gains ours
        k_c: 100.0                # [N/m] CoM hold, as Eq. 35a
        d_c: 250.0                # [N s/m]
        k_eps: 750.0              # [N m/rad] attitude hold, as Eq. 35b
        d_omega: 300.0            # [N m s/rad]
        k_p: 150.0                # [N/m] end-effector position
        d_p: 40.0                 # [N s/m]
        # Orientation and null-space gains act on the light wrist (joint 7: ~0.003 kg m^2):
        # at 200 Hz a damping d needs d dt / I < 1 to stay stable in discrete time.
        k_o: 1.0                  # [N m/rad] end-effector orientation
        d_o: 0.1                  # [N m s/rad]
        d_null: 0.05              # [N m s/rad] damping of the arm's redundant motion
      delta_p: 0.60               # [m] Eq. 59, the paper's value (0 allowed: stay)
      delta_q: 0.26               # [rad] Eq. 60, the paper's value (0 allowed)
      modes:                      # REACTION -> HOLD (ours)
        clear_time: 0.5           # [s] no contact reported for this long ...
        settle_position: 0.05     # [m] ... and CoM within this of its set point ...
        settle_joints: 0.05       # [rad] ... joints within this ...
        settle_speed: 0.01        # [m/s] ... and the CoM nearly at rest
      hold_ee:                    # the hold_ee reaction while holding a target (ours, Sect. VII)
        delta_p: 0.15             # [m] the CoM's escape (Eq. 59): the base moves ~0.17 m, which
                                  # the arm absorbs with the end effector held
        gains:                    # the coordinated controller (as nominal) holding the target:
          k_c: 100.0              # [N/m] CoM, as nominal
          d_c: 250.0              # [N s/m]
          k_eps: 750.0            # [N m/rad] attitude, as nominal
          d_omega: 300.0          # [N m s/rad]
          k_p: 2000.0             # [N/m] end effector: the 20 kg target's inertia is on it
          d_p: 300.0              # [N s/m]
          k_o: 60.0               # [N m/rad] (the target's 0.3 kg m^2 on the wrist)
          d_o: 0.5                # [N m s/rad] d dt / I < 1 still holds for the bare wrist
          d_null: 0.05            # [N m s/rad]
      safe:                       # SAFE: zero thrust, rate damping, joints braked (ours)
        d_omega: 300.0            # [N m s/rad]
        # [N m s/rad] per joint: the wrist is light (joint 7: ~0.003 kg m^2) and a damping d is
        # stable at 200 Hz only with d dt / I < 1 (a scalar 10 made SAFE diverge in 20 ms):
        # the reaction's D* of the paper, joints 1-4 rounded down.
        d_q: [10.0, 10.0, 10.0, 10.0, 0.7, 0.7, 0.04]
