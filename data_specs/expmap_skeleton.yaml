# The 32-joint skeleton of the Human3.6M exponential-map release (human-motion-prediction research:
# Jain et al. S-RNN, Martinez et al. 2017, DMGNN). Source: GitHub limaosen0/DMGNN,
# h36m-short/processor/data_tools.py (_some_variables, revert_coordinate_space); described in
# shared/data/h36m_motion/README.md. One fixed skeleton for all subjects (bone lengths not subject-specific).
fps: 50.0            # full rate; the research loaders subsample by 2 to 25 Hz
channels:
  n_values: 99       # per frame (comma-separated text line)
  root_delta_position: [0, 3]   # cols 0-2: root translation delta, mm, in the previous frame's root frame
  root_delta_rotation: [3, 6]   # cols 3-5: root rotation delta, exp-map (rad)
  # joint j = 1..31: cols 3 + 3j .. 5 + 3j, exp-map of its rotation w.r.t. its parent (row-vector convention)
  joint_stride: 3
# FK frame is y-up; dwbench's world is z-up: (x, y, z) -> (x, -z, y) (a proper rotation, Rx(+90 deg)).
y_up_to_z_up: [[1, 0, 0], [0, 0, -1], [0, 1, 0]]
parents: [-1, 0, 1, 2, 3, 4, 0, 6, 7, 8, 9, 0, 11, 12, 13, 14, 12, 16, 17, 18, 19, 20, 19, 22, 12, 24, 25, 26, 27, 28, 27, 30]
# offset of joint j from its parent, mm, in the parent's (FK, y-up) frame
offsets:
  - [0, 0, 0]
  - [-132.948591, 0, 0]
  - [0, -442.894612, 0]
  - [0, -454.206447, 0]
  - [0, 0, 162.767078]
  - [0, 0, 74.999437]
  - [132.948826, 0, 0]
  - [0, -442.894413, 0]
  - [0, -454.20659, 0]
  - [0, 0, 162.767426]
  - [0, 0, 74.999948]
  - [0, 0.1, 0]
  - [0, 233.383263, 0]
  - [0, 257.077681, 0]
  - [0, 121.134938, 0]
  - [0, 115.002227, 0]
  - [0, 257.077681, 0]
  - [0, 151.034226, 0]
  - [0, 278.882773, 0]
  - [0, 251.733451, 0]
  - [0, 0, 0]
  - [0, 0, 99.999627]
  - [0, 100.000188, 0]
  - [0, 0, 0]
  - [0, 257.077681, 0]
  - [0, 151.031437, 0]
  - [0, 278.892924, 0]
  - [0, 251.72868, 0]
  - [0, 0, 0]
  - [0, 0, 99.999888]
  - [0, 137.499922, 0]
  - [0, 0, 0]
# joints used to find the floor: ankles and toe bases (the toe sites bend below the floor, so they are left out)
foot_joints: [3, 4, 8, 9]
# 32 -> h36m17 (same selection as VideoPose3D / mmpose)
to_h36m17: [0, 1, 2, 3, 6, 7, 8, 12, 13, 14, 15, 17, 18, 19, 25, 26, 27]
