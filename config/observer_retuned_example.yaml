# An overlay for the replay regression workflow (README, "Regression on recorded
# data"): pass it after config/observer.yaml (`freeflyer run observer --params-file
# config/observer_retuned_example.yaml`); each parameter here replaces the one of
# the same name, the others stay. Not a complete file: check-config does not load it.
# Example change: detection thresholds (Eq. 22) doubled.
/**/observer:
  ros__parameters:
    observer:
      thresholds:
        m_ext_c: [1.0, 1.0, 1.0]
        tau_ext_star: [1.0, 1.0, 1.0, 1.0, 0.8, 0.8, 0.6]
