# Plant simulator node (freeflyer-plant): time model and integration.
/**:
  ros__parameters:
    plant:
      control_rate: 200.0           # [Hz] tick of /clock, /truth/* and the control path
      integration_rate: 1000.0      # [Hz] RK4 substeps (5 per tick)
      mode: lockstep                # lockstep | realtime (BRIEF.md, "Time")
      realtime_factor: 1.0          # realtime mode: simulated seconds per wall second
      lockstep_timeout: 2.0         # [s wall] wait for the tick's commands before stepping without them
      startup_timeout: 20.0         # [s wall] wait for the command publishers before tick 0
      stall_limit: 10               # lockstep: once the graph has answered a tick, this many ticks
                                    # in a row stepped after a time-out end the run (exit 1): stalled
      exit_at_end: true             # stop the node when the scenario's duration is reached
      wait_for_recorder: false      # true (freeflyer launch --bag): tick 0 is re-sent until a
                                    # recorder subscribes too, so the bag has every tick
      grasp:                        # the grasped target's spring-damper (sim_bridge/grasp.py), ours.
                                    # The lightest directions of the ee (operational-space inertia
                                    # at the paper's pose): 3.0 kg, and 0.003 kg m^2 about joint 7;
                                    # these give omega h <= 0.09 at the 1 kHz substep, damping ratio
                                    # ~0.7 (README, "Values that are ours")
        stiffness: 2.0e+4           # [N/m] k: 1 mm under 20 N
        damping: 300.0              # [N s/m] d
        angular_stiffness: 20.0     # [N m/rad] k_r
        angular_damping: 0.35       # [N m s/rad] d_r
        closing_time: 0.05          # [s] the gripper closes (and opens) over this: the wrench ramps
