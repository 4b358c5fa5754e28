# Collision observer and isolator (flight/observer.py, flight/isolation.py):
# momentum residuals (Eq. 20a, 72, 20c), detection thresholds (Eq. 22) and the
# isolation parameters (Eq. 26-30). "paper" = the paper's value, "ours" = not
# given by the paper (README, "Values that are ours").
/**/observer:
  ros__parameters:
    observer:
      gains:                        # K of Eq. 20-21, 72 [1/s]: residual time constant 1/K
        k_f: 5.0                    # f_ext_t (Eq. 20a), ours: lower than K_m, K_tau because v_b
                                    # comes from the 3 Hz camera through the velocity KF (Sect. IV)
        k_m: 20.0                   # m_ext_c (Eq. 72), paper (Sect. VI.A: 20 s^-1)
        k_tau: 20.0                 # tau_ext_star (Eq. 20c), paper (Sect. VI.A: 20 s^-1)
        k_f_isolation: 20.0         # f_ext_t again (Eq. 20a), for the isolation's fit only (force_residual), ours:
                                    # k_m and k_tau's, so that the three residuals the isolation fits share one
                                    # transient after an onset and their wrench keeps its line of action (at k_f the
                                    # force lags ~1 s and pulls the point off; at 15 the base's p95 was 4.7 cm, README)
      hold_v_b_corrections: true    # ours: at a sample where the velocity KF corrected v_b (a camera update: its
                                    # covariance drops), Eq. 20a's integrand keeps the force of the sample before,
                                    # since the correction is not a force (flight/observer.py); false: Eq. 20a as is
      thrust: pwm_model             # ours: the base force and torque of the integrands (Eq. 11 inverted) are the
                                    # thrusters' over each tick, modelled from the valve on-times the allocator
                                    # commanded (PWM, valve delay, rise and fall of config/actuators.yaml: a pulse
                                    # or nothing in a 5 ms tick, 2 N rms off f_b); allocated: the allocator's
                                    # f_b held over the tick, no thruster torque (the paper)
      thresholds:                   # epsilon_k of Eq. 22 [N m], ours (the paper gives none): about
                                    # 10x the residual noise from Table 3's 0.2 N m torque sensors
                                    # filtered at K = 20 s^-1 (~0.045 N m), above the PWM force
                                    # ripple on m_c and tau_star; the wrist joints see less
        m_ext_c: [0.5, 0.5, 0.5]
        tau_ext_star: [0.5, 0.5, 0.5, 0.5, 0.4, 0.4, 0.3]
      isolation:                    # all ours (the paper's Fig. 2 scheme has no parameters)
        min_force: 1.0              # [N] a contact force estimated below this is not isolated (its line is noise)
        surface_margin: 0.01        # [m] shapes inflated by this for the intersection of the line of action
        max_relative_delta: 0.1     # sanity gate: a candidate's Eq. 30 misfit must be below this times |[m_hat; tau_hat]|
        tie_tolerance: 1.0e-4       # misfits within this times |[m_hat; tau_hat]| of the best tie (a line through
                                    # a joint axis); then outer surface, most normal incidence
        switch_ticks: 5             # over a contact episode the per-tick points are averaged on the tracked body;
                                    # another body replaces it after winning this many ticks in a row
        outer_surface: true         # a candidate point buried in another body (not on the robot's outer surface)
                                    # loses to any candidate on it; false: that rule among tied candidates only
        force_residual: true        # fit f_ext_t_hat (Eq. 20a) too, beyond the paper: a weighted least squares
                                    # over all 13 residuals, which sees the weak directions near the base (ISOLATION.md);
                                    # false: the paper's fit of m_ext_c_hat and tau_ext_star_hat alone
        residual_sigma:             # [N, N m, N m] each residual's noise, its rows' weight 1/sigma (with force_residual);
          f_ext_t: 0.5              # contact-free (std per component) f_ext_t at k_f_isolation: 0.06-0.09 N on
                                    # calibration_nominal and contact_free_long (the KF's corrections held, the thrust
                                    # modelled), 0.10-0.16 N in the capture case's contact; chosen on the sweep and that
                                    # case (0.8 N: its point 1.43 cm > 1.4; README)
          m_ext_c: 0.025            # measured: m_ext_c 0.008-0.023 N m, tau* 0.042-0.046 N m
          tau_ext_star: 0.045
      sensor_faults:                # sensor-fault detection before the residuals (flight/fdir.py), all ours
        encoder_window: 0.1         # [s] encoder increment vs the integrated joint-velocity sensor over this window
        encoder_threshold: 2.0e-3   # [rad] their difference above this flags the joint (~30x the noise of Table 3)
        hold_time: 0.5              # [s] a flagged fault stays flagged this long; then the residuals restart
