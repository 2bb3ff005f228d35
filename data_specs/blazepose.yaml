# The `render:blazepose` 2D source: BlazePose's landmark network on rendered people (dwbench/data/blazepose.py,
# dwbench/data/render_source.py). Facts as data: the code reads the model's file, its input, its heatmap output and
# the mapping to h36m17 from here.
model:
  # "BlazePose GHUM 3D" (MediaPipe's model card), full variant; Apache-2.0 (mediapipe-0.10.14.dist-info/LICENSE).
  # The wheel ships the file; later mediapipe releases do not. It is read in place, mediapipe is never imported
  # (0.10.14 wants numpy < 2): `pip install --no-deps mediapipe==0.10.14`, run by ai-edge-litert.
  name: BlazePose GHUM 3D (full)
  licence: Apache-2.0
  package: mediapipe
  package_version: 0.10.14
  file: modules/pose_landmark/pose_landmark_full.tflite
  sha256: e9a5c5cb17f736fafd4c2ec1da3b3d331d6edbe8a0d32395855aeb2cdfd64b9f
  runtime: ai-edge-litert
  extra: render
  # input_1: (1, 256, 256, 3) float32 RGB. mediapipe feeds [0, 1]; on rendered people the heatmaps' error is
  # the lower of the two with it (measured: benchmarks/render_blazepose.py --input-range).
  input_size: 256
  input_range: [0.0, 1.0]
  # Identity_3: (1, 64, 64, 39) logits, channel b = landmark b, 4 input px per cell (cell i covers input px
  # 4i - 0.5 .. 4i + 3.5, the crop affine's convention at 64 px).
  heatmap_output: Identity_3
  # Identity_1: (1, 1) the pose flag, the probability (already past its sigmoid) that a person is in the crop
  # (mediapipe drops its tracked box below 0.5); the --images crop search picks boxes by it.
  presence_output: Identity_1
  heatmap_size: 64
  n_landmarks: 39

# The crop: the square box around the *projected ground-truth* 2D joints of the view and frame, side 1.25 x their
# larger extent (dwbench.data.heatmaps.crop_boxes; the Human3.6M protocols and the official DenseWarper code crop
# from the GT box the same way), rendered at 256 x 256 px; the heatmaps' affine is that box onto 64 px. The ground
# truth poses the mannequin and places this box; the network sees only the rendered image.

# BlazePose landmarks 0-32 (the published topology; left and right are the person's own): 0 nose; 1-3 left eye
# inner, eye, outer; 4-6 right eye inner, eye, outer; 7 left ear; 8 right ear; 9-10 mouth; 11/12 left/right
# shoulder; 13/14 elbows; 15/16 wrists; 17-22 hand points; 23/24 left/right hip; 25/26 knees; 27/28 ankles;
# 29-32 heels and toes; 33-38 auxiliary.
#
# The mapping, as the field's COCO -> Human3.6M converters do it (mmpose's body3d demo,
# convert_keypoint_definition): limbs directly; pelvis = mid-hips, thorax = mid-shoulders, spine = mid(pelvis,
# thorax), neck_nose = the nose; head = mid(mid-eyes, mid-ears) (mmpose uses mid-eyes alone; the ears bring it
# nearer the skull's centre, still below h36m17's head joint: a systematic offset a real converter has too).
#
# A joint is a landmark index or a named midpoint. Heatmaps: a landmark's map is its channel's softmax (the
# network's distribution of where it is) scaled to peak = sigmoid(max logit) (its confidence); a midpoint's map is
# the distribution of the mean of its two points (the convolution of their distributions, binned back to the
# 64-px grid: its mean is the mean of theirs) scaled to peak = the mean of their peaks. Keypoints are decoded from
# these maps by the windowed soft-argmax every heatmap source uses; confidence = the map's peak.
# Values below `floor` x the map's peak are set to 0 (the Gaussian sources' 3-sigma window cuts at exp(-4.5) = 0.011
# of the peak): the network's long tails of tiny values would otherwise make dense stores ~10x larger.
floor: 0.01
midpoints:
  mid_eyes: [2, 5]
  mid_ears: [7, 8]
  pelvis: [23, 24]
  thorax: [11, 12]
  spine: [pelvis, thorax]
  head: [mid_eyes, mid_ears]
to_h36m17:
  pelvis: pelvis
  r_hip: 24
  r_knee: 26
  r_ankle: 28
  l_hip: 23
  l_knee: 25
  l_ankle: 27
  spine: spine
  thorax: thorax
  neck_nose: 0
  head: head
  l_shoulder: 11
  l_elbow: 13
  l_wrist: 15
  r_shoulder: 12
  r_elbow: 14
  r_wrist: 16
