# Actuator allocation node (freeflyer-allocator): Eq. 11, thruster PWM, VSCMG steering Eq. 67-71.
/**/allocator:
  ros__parameters:
    allocator:
      steering:                 # weighted singularity-robust inverse (all ours)
        sr_lambda0: 0.4         # [(N m s)^2] damping added to G Wt G^T at a singularity, ~(I_ws omega_w)^2 / 100
        sr_mu: 5.0e-3           # damping = sr_lambda0 exp(-sr_mu det(G Wt G^T)): negligible above det ~ 5e+3 (7e+4 at zero gimbal angles)
        gimbal_weight: 1.0      # prefer gimbal rates (CMG mode) ...
        wheel_weight: 0.05      # ... over wheel accelerations (RW mode)
