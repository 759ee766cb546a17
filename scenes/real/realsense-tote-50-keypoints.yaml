# RealSense tote sample cut into 10-frame fragments fused from the given
# poses, for mining real keypoint-matching patches (`matchfuse bench keypoints`).
name: realsense-tote-50-keypoints
source:
  dataset:
    path: ../../../shared/data/realsense-tote-50
pipeline: ../../configs/close-range.yaml
output: ../../out/realsense-tote-50-keypoints
overrides:
  fragment: {poses: given, frames: 10}
