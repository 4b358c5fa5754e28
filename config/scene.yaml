# The 3D scene on /scene/markers (sim_bridge/scene.py): how often and how it is drawn (ours).
# The robot's own colours are in robot.yaml (visual), which the URDF shares.
/**:
  ros__parameters:
    scene:
      rate: 25.0                      # [Hz] simulated (the ICD: 20-50 Hz)
      force_scale: 0.01               # [m/N] length of a contact-force arrow per newton
      arrow_width: 0.015              # [m] shaft diameter of the force arrows
      point_radius: 0.015             # [m] the true and the isolated contact points
      com_radius: 0.03                # [m] the CoM and its set point
      plane_size: 3.0                 # [m] edge of the square slab drawn for a plane obstacle
      plane_thickness: 0.01           # [m] its thickness, behind the plane
      colors:                         # RGBA in [0, 1]
        obstacle: [0.85, 0.30, 0.20, 0.6]
        contact_true: [0.90, 0.10, 0.10, 1.0]
        contact_estimated: [0.10, 0.50, 1.00, 1.0]
        com: [0.10, 0.80, 0.20, 1.0]
        com_setpoint: [0.95, 0.85, 0.10, 1.0]
