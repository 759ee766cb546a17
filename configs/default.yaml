# matchfuse pipeline defaults (the paper's settings where it gives them).
# A scene names a pipeline file with `pipeline:` and changes single fields
# with `overrides:`; any field left out keeps the default written here.
ingest:
  depth_min_m: 0.3        # closer depth is invalid
  depth_max_m: 6.0        # farther depth is invalid (3DMatch drops > 6 m)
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
  photometric_weight: 0.3 # intensity term; keeps ICP from sliding along flat textured walls (0 = off)
  photometric_from_level: 2  # coarsest level (0 = finest) with the intensity term
