# Close-range captures (RealSense tote/shelf, 0.1–1.5 m): finer voxels,
# a nearer depth window.
ingest:
  depth_min_m: 0.1
  depth_max_m: 1.5
fragment:
  frames: 50
  overlap: 0
  poses: track
tsdf:
  voxel_size_m: 0.004
  truncation_m: 0.02
  max_weight: 128.0
  memory_budget_mb: 4096
tracking:
  iterations: [6, 10, 20]
  max_distance_m: 0.03
  max_normal_angle_deg: 30
  min_inlier_fraction: 0.2
  max_step_m: 0.1
  max_step_deg: 20
  photometric_weight: 0.2
  photometric_from_level: 1  # auto-exposure close range: fine levels only
