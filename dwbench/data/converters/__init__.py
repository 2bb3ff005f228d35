"""Converters from published Human3.6M / MPI-INF-3DHP releases to :class:`dwbench.data.sequence.SequenceData`.

One module per release format, each exposing a ``load_*`` function that returns a list of sequences
(gt3d (T, 17, 3) float32 mm world frame, h36m17 order; cameras; fps; 2D detections as ``Source2D``):

* :mod:`.videopose3d`  -- ``data_3d_h36m.npz`` + ``data_2d_h36m_<detector>.npz``;
* :mod:`.h36m_toolbox` -- H36M-Toolbox ``h36m_train.pkl`` / ``h36m_validation.pkl`` + ``camera_data.pkl``;
* :mod:`.mmpose`       -- mmpose ``*_h36m_body3d.npz`` + ``cameras.pkl``;
* :mod:`.expmap`       -- the exponential-map text release (99 values per frame) through forward kinematics;
* :mod:`.mpi_inf_3dhp` -- MPI-INF-3DHP ``annot.mat`` + ``camera.calibration`` and the test set ``annot_data.mat``.

:mod:`.calibration` reads the Skeletool ``camera.calibration`` format and :mod:`.rig` places motion in a camera rig.

A researcher's own recording (``dwbench prepare custom``, ``data_specs/custom.md``): :mod:`.opencv_rig` reads an
OpenCV calibration (cv2.FileStorage YAML or JSON), :mod:`.detections` COCO / mmpose / npy 2D detections, and
:mod:`.custom` maps them onto frames and builds the store (3D ground truth optional).
"""
