# The free-flying robot: a 1.2 m cubic spacecraft carrying a 7-DoF arm.
# Masses, inertias and link lengths: the paper's Table 1. Everything marked
# "ours" is not given by the paper (README, "Values that are ours").
# Frames (ICD): base = spacecraft body frame B, origin at the spacecraft CoM;
# link_i has its origin on joint i's axis; a link extends along its own +z.
/**:
  ros__parameters:
    robot:
      base:
        mass: 150.0                         # [kg] Table 1 (includes the VSCMG point masses)
        inertia: [15.0, 21.8, 18.8]         # [kg m^2] principal, about the base CoM, Table 1
        shape:                              # contact geometry, in base (ours: the 1.2 m cube)
          type: box
          center: [0.0, 0.0, 0.0]
          half_extents: [0.6, 0.6, 0.6]
      arm:
        mount_position: [0.0, 0.0, 0.6]     # [m] joint 1 on the +z face, in base (ours)
        # Link i: length l_i (Table 1) from joint i to joint i+1 along link_i's +z;
        # mass and principal inertias about its CoM (Table 1); CoM at mid-length (ours);
        # joint i's axis in link_i (= parent frame at q_i = 0), alternating z / y as
        # on DLR/KUKA arms (ours); capsule radius for contact (ours).
        links:
          link_1: {length: 0.2,  mass: 2.71, inertia: [0.023, 0.023, 0.005], com: [0.0, 0.0, 0.1],   joint_axis: [0.0, 0.0, 1.0], radius: 0.07}
          link_2: {length: 0.2,  mass: 2.71, inertia: [0.026, 0.026, 0.053], com: [0.0, 0.0, 0.1],   joint_axis: [0.0, 1.0, 0.0], radius: 0.07}
          link_3: {length: 0.2,  mass: 2.54, inertia: [0.014, 0.014, 0.005], com: [0.0, 0.0, 0.1],   joint_axis: [0.0, 0.0, 1.0], radius: 0.06}
          link_4: {length: 0.2,  mass: 2.50, inertia: [0.028, 0.028, 0.005], com: [0.0, 0.0, 0.1],   joint_axis: [0.0, -1.0, 0.0], radius: 0.06}
          link_5: {length: 0.19, mass: 1.30, inertia: [0.026, 0.026, 0.026], com: [0.0, 0.0, 0.095], joint_axis: [0.0, 0.0, 1.0], radius: 0.05}
          link_6: {length: 0.12, mass: 1.57, inertia: [0.003, 0.003, 0.003], com: [0.0, 0.0, 0.06],  joint_axis: [0.0, 1.0, 0.0], radius: 0.05}
          link_7: {length: 0.0,  mass: 0.2,  inertia: [0.003, 0.003, 0.003], com: [0.0, 0.0, 0.0],   joint_axis: [0.0, 0.0, 1.0], radius: 0.04}
        ee_offset: [0.0, 0.0, 0.06]         # [m] end-effector frame E in link_7 (ours: a short tool flange)
      visual:                               # colours of the visual geometry, RGBA in [0, 1] (ours)
        base_color: [0.80, 0.66, 0.30, 1.0] # the base box (gold foil)
        link_color: [0.62, 0.66, 0.72, 1.0] # the arm's capsules
