# Joint layouts known to dwbench. Facts as data: the code asks dwbench.data.joints, never re-derives them.
# h36m17 is the canonical layout of every store (VideoPose3D / mmpose order).
h36m17:
  names: [pelvis, r_hip, r_knee, r_ankle, l_hip, l_knee, l_ankle, spine, thorax, neck_nose, head,
          l_shoulder, l_elbow, l_wrist, r_shoulder, r_elbow, r_wrist]
  parents: [-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 9, 8, 11, 12, 8, 14, 15]
  left: [4, 5, 6, 11, 12, 13]
  right: [1, 2, 3, 14, 15, 16]
  root: 0
  # The same joints under other toolkits' names, in the same order (a join by name needs them):
  # mmpose's Human3.6M dataset (configs/_base_/datasets/h36m.py, keypoint_info).
  aliases:
    mmpose: [root, right_hip, right_knee, right_foot, left_hip, left_knee, left_foot, spine, thorax, neck_base,
             head, left_shoulder, left_elbow, left_wrist, right_shoulder, right_elbow, right_wrist]
# Human3.6M full 32-joint mocap skeleton (VideoPose3D common/h36m_dataset.py parents).
h36m32:
  parents: [-1, 0, 1, 2, 3, 4, 0, 6, 7, 8, 9, 0, 11, 12, 13, 14, 12, 16, 17, 18, 19, 20, 19, 22, 12, 24, 25, 26, 27, 28, 27, 30]
  to_h36m17: [0, 1, 2, 3, 6, 7, 8, 12, 13, 14, 15, 17, 18, 19, 25, 26, 27]
  # H36M-Toolbox picks 16 (left clavicle base) instead of 13 as thorax; both hang off joint 12.
  to_h36m17_toolbox: [0, 1, 2, 3, 6, 7, 8, 12, 16, 14, 15, 17, 18, 19, 25, 26, 27]
# MPI-INF-3DHP 28-joint training skeleton.
mpi_inf_3dhp28:
  names: [spine3, spine4, spine2, spine, pelvis, neck, head, head_top, left_clavicle, left_shoulder,
          left_elbow, left_wrist, left_hand, right_clavicle, right_shoulder, right_elbow, right_wrist,
          right_hand, left_hip, left_knee, left_ankle, left_foot, left_toe, right_hip, right_knee,
          right_ankle, right_foot, right_toe]
  to_h36m17: [4, 23, 24, 25, 18, 19, 20, 3, 5, 6, 7, 9, 10, 11, 14, 15, 16]
  to_3dhp17: [7, 5, 14, 15, 16, 9, 10, 11, 23, 24, 25, 18, 19, 20, 4, 3, 6]
# MPI-INF-3DHP 17-joint test order (annot_data.mat, mmpose mpi_inf_3dhp config).
mpi_inf_3dhp17:
  names: [head_top, neck, r_shoulder, r_elbow, r_wrist, l_shoulder, l_elbow, l_wrist, r_hip, r_knee,
          r_ankle, l_hip, l_knee, l_ankle, pelvis, spine, head]
  root: 14
  to_h36m17: [14, 8, 9, 10, 11, 12, 13, 15, 1, 16, 0, 5, 6, 7, 2, 3, 4]
# COCO 17 keypoints (Detectron pt_coco detections). Mapping to h36m17 is approximate: see joints.py.
coco17:
  names: [nose, l_eye, r_eye, l_ear, r_ear, l_shoulder, r_shoulder, l_elbow, r_elbow, l_wrist, r_wrist,
          l_hip, r_hip, l_knee, r_knee, l_ankle, r_ankle]
  # Approximate: COCO has no pelvis, spine, thorax or head-top joint. -1 = no counterpart, filled by
  # interpolate_h36m17 (mean of the listed COCO joints) with the given confidence. The hip midpoint and the
  # shoulder midpoint are close to H36M's pelvis and thorax (confidence 1); spine (mean of hips and shoulders)
  # and head (mean of eyes and ears, below H36M's head joint) are rough (confidence 0, so confidence-weighted
  # methods ignore them). neck_nose <- COCO nose.
  to_h36m17: [-1, 12, 14, 16, 11, 13, 15, -1, -1, 0, -1, 5, 7, 9, 6, 8, 10]
  # mmpose's COCO dataset (configs/_base_/datasets/coco.py, keypoint_info).
  aliases:
    mmpose: [nose, left_eye, right_eye, left_ear, right_ear, left_shoulder, right_shoulder, left_elbow,
             right_elbow, left_wrist, right_wrist, left_hip, right_hip, left_knee, right_knee, left_ankle,
             right_ankle]
  interpolate_h36m17:
    pelvis: {from: [11, 12], confidence: 1.0}
    spine: {from: [5, 6, 11, 12], confidence: 0.0}
    thorax: {from: [5, 6], confidence: 1.0}
    head: {from: [1, 2, 3, 4], confidence: 0.0}
# The official DenseWarper code's 20 heatmap channels (96 x 96): the union of its datasets' joints. thorax,
# upper_neck and head_top are empty channels; its "neck" is h36m17's thorax and its "nose" h36m17's neck_nose
# (the 17 it uses, in h36m17 order, are to_h36m17).
densewarper20:
  names: [root, rhip, rkne, rank, lhip, lkne, lank, belly, thorax, neck, upper_neck, nose, head, head_top,
          lsho, lelb, lwri, rsho, relb, rwri]
  to_h36m17: [0, 1, 2, 3, 4, 5, 6, 7, 9, 11, 12, 14, 15, 16, 17, 18, 19]

# Channel names dwbench.data.joints recognises in a file of a researcher's own heatmaps or keypoints, by name
# (lower case; spaces and hyphens read as underscores): a known layout's exact name list above (its own names or
# an alias list, in its order) is mapped by its to_h36m17; any other list joins by these spellings.
joint_spellings:
  pelvis: [pelvis, root, mid_hip]
  r_hip: [r_hip, right_hip, rhip]
  r_knee: [r_knee, right_knee, rkne, rknee]
  r_ankle: [r_ankle, right_ankle, right_foot, rank, rankle]
  l_hip: [l_hip, left_hip, lhip]
  l_knee: [l_knee, left_knee, lkne, lknee]
  l_ankle: [l_ankle, left_ankle, left_foot, lank, lankle]
  spine: [spine, belly]
  thorax: [thorax]
  neck_nose: [neck_nose, neck_base]
  head: [head]
  l_shoulder: [l_shoulder, left_shoulder, lsho]
  l_elbow: [l_elbow, left_elbow, lelb]
  l_wrist: [l_wrist, left_wrist, lwri]
  r_shoulder: [r_shoulder, right_shoulder, rsho]
  r_elbow: [r_elbow, right_elbow, relb]
  r_wrist: [r_wrist, right_wrist, rwri]
  nose: [nose]
  l_eye: [l_eye, left_eye]
  r_eye: [r_eye, right_eye]
  l_ear: [l_ear, left_ear]
  r_ear: [r_ear, right_ear]

# h36m17 joints a layout lacks, as the field's COCO -> Human3.6M converters derive them (mmpose's body3d demo,
# convert_keypoint_definition; data_specs/blazepose.yaml): each joint's alternatives, the first whose points all
# exist wins; an alternative is one point (copied) or two (their midpoint); a point is a channel or another entry.
derive_h36m17:
  pelvis: [[l_hip, r_hip]]
  thorax: [[l_shoulder, r_shoulder]]
  spine: [[pelvis, thorax]]
  neck_nose: [[nose]]
  head: [[mid_eyes, mid_ears], [mid_eyes], [mid_ears], [nose]]
  mid_eyes: [[l_eye, r_eye]]
  mid_ears: [[l_ear, r_ear]]
