# RealSense tote sample, one fragment from the given poses.
name: realsense-tote-50-given
source:
  dataset:
    path: ../../../shared/data/realsense-tote-50
pipeline: ../../configs/close-range.yaml
output: ../../out/realsense-tote-50-given
overrides:
  fragment: {poses: given}
