# matchfuse pipeline defaults (the paper's settings where it gives them).
# A scene names a pipeline file with `pipeline:` and changes single fields
# with `overrides:`; any field left out keeps the default written here.
ingest:
  depth_min_m: 0.3        # closer depth is invalid
  depth_max_m: 6.0        # farther depth is invalid (3DMatch drops > 6 m)
  colour_registration: auto  # auto: estimate from depth and colour edges whether colour is registered to depth, resample it when not | off
fragment:
  frames: 50              # frames per fragment (3DMatch: 50)
  overlap: 0              # frames shared by consecutive fragments
  poses: track            # track | given
tsdf:
  voxel_size_m: 0.006     # 3DMatch fragments: 6 mm
  truncation_m: 0.03      # 5 voxels
  max_weight: 128.0
  memory_budget_mb: 4096
tracking:                 # frame-to-model point-to-plane ICP inside fragments
  iterations: [6, 10, 20] # per pyramid level, finest first (3 levels)
  max_distance_m: 0.05    # correspondence gate at the finest level (x2 per coarser level)
  max_normal_angle_deg: 30
  min_inlier_fraction: 0.25   # a frame with fewer matched pixels fails and is skipped
  max_step_m: 0.2         # a frame moving farther than this from the previous one fails
  max_step_deg: 20
  photometric_weight: 1.0 # intensity term (brightness gain/offset fitted per frame); keeps ICP from sliding along plain walls (0 = off)
  photometric_from_level: 2  # coarsest level (0 = finest) with the intensity term
  photometric_subspace_ratio: 0.05  # intensity only along directions the geometry constrains weakly (eigenvalue below this fraction of the largest; 0 = every direction)
  photometric_constrained_weight: 0.1  # with a subspace: the intensity term's weight in the directions the geometry constrains, as a share (0-1)
  photometric_max_cost_increase: 0.05  # ... raised up to the full weight while the intensity step raises the geometric cost by at most this fraction (0 = never)
features:                 # geometric keypoints and descriptors on each fragment
  descriptor: 3dmatch     # 3dmatch | fpfh | spin
  keypoints: 5000         # per fragment (the paper)
  weights: ""             # a .mfnet file; empty = the shipped model
  seed: 1
  common_orientation: true  # patches of all fragments in the first fragment's camera axes (via odometry)
colour:                   # SIFT-style features on keyframes
  keyframe_every: 10      # every k-th frame of a fragment
  max_features: 1500      # per keyframe, strongest first
  contrast_threshold: 0.04
  edge_threshold: 10
  upsample: false
  ratio: 0.8              # Lowe's ratio test
  depth_edge_fraction: 0.03   # drop keypoints on depth edges
matching:                 # fragment pairs: candidates, RANSAC verification, merging
  mode: both              # geometry | colour | both
  candidates_per_fragment: 8   # best pairs by descriptor-space retrieval (+ consecutive)
  retrieval_descriptors: 256
  retrieval_shortlist: 24      # partners scored per fragment, the most similar by bag of words
  min_inliers: 15         # per modality
  min_inlier_ratio: 0.0
  min_overlap: 0.2        # of the second fragment within 5 cm after alignment
  geometry_threshold_m: 0.05
  colour_threshold_m: 0.03
  agree_deg: 5            # both modalities verified: their models must agree
  agree_m: 0.1
  seed: 1
ba:                       # bundle adjustment of fragment poses and landmarks
  init: global            # global (rotation sync + translation averaging) | odometry
  kernel: cauchy          # squared | huber | cauchy | geman_mcclure
  kernel_scale: 3.0       # in sigma units
  max_iterations: 50
  reject_edge_m: 0.05     # pair edges with a larger median residual are rejected, worst first
  max_rejections: 50
  odometry: true          # tracking links between consecutive fragments as constraints
  odometry_sigma_m: 0.005  # about the tracking drift over a fragment
  odometry_points: 20
  odometry_init_weight: 2  # an odometry link in the global initialisation; a pair edge weighs inliers/50 (at most 4)
  line_process: true      # pose graph with a line process before BA: pairs no cycle supports are switched off
  line_process_scale_m: 0.05  # floor of the scale (the larger of this and 3x the pairs' median residual)
  depth_check: true       # verified pairs whose raw depth frames contradict them (free space) stay out of the pose graph
refine:                   # every frame re-aligned to the global model after BA
  rounds: 1               # 0 = off
  iterations: [0, 4, 4]   # ICP per pyramid level, finest first; 0 leaves a level out
  voxel_size_m: 0.006     # the model the frames are aligned to
  truncation_m: 0.03
  max_move_m: 0.1         # a frame that would move farther keeps its BA pose
  max_turn_deg: 5
global:                   # the final TSDF
  voxel_size_m: 0.01
  truncation_m: 0.04
  frame_step: 1
  chunks: 0               # chunks of space to fuse in; 0: one volume when it fits in memory, else as many as needed
export:                   # formats other tools read, written at the end of a run (docs/exports.md)
  formats: []             # any of colmap, nerfstudio, open3d; `matchfuse export` writes them on demand
