# Actuator faults while holding the pose (ours, beyond the paper; issue 8): a thruster that
# fails off, one that fails on for half a second, a VSCMG gimbal that locks. The flight
# software has no thruster or gimbal health telemetry, so it must keep a bounded state with
# what it measures: the observer sees the failed-on thruster as what it physically is, an
# unexpected force and torque on the base (it reports a contact there: flight/fdir.py says
# why it cannot tell the two apart); HOLD does not react to contacts, so the controller keeps
# holding the pose with the remaining actuators.
/**:
  ros__parameters:
    scenario:
      name: faults_actuators
      description: "Thruster 3 fails off, thruster 1 fails on for 0.5 s, VSCMG 2's gimbal locks; hold pose, no obstacle"
      duration: 3.0
      seed: 13
      initial_state:
        joint_positions: [0.0, 0.6, 0.0, -1.2, 0.0, 0.6, 0.0]
      controller:
        initial_mode: HOLD
        reaction_enabled: true
      faults:
        thruster_3_off:                # -x, at (0.6, 0.4, 0): its partner thruster_4 pushes alone
          type: thruster_failed_off
          thruster: thruster_3
          start: 0.5
        thruster_1_on:                 # +x 4 N and -1.6 N m about z, from the period at 1.0 s
          type: thruster_failed_on
          thruster: thruster_1
          start: 1.0
          duration: 0.5
        gimbal_2_locked:
          type: gimbal_lock
          vscmg: 2
          start: 1.8
