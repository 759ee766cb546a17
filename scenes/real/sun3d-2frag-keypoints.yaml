# SUN3D sample cut into 10-frame fragments fused from the given poses, for
# mining real keypoint-matching patches (`matchfuse bench keypoints`): the
# two 50-frame chunks are too short for 50-frame fragments to pair up.
name: sun3d-2frag-keypoints
source:
  dataset:
    path: ../../../shared/data/sun3d-2frag
    layout: 3dmatch
output: ../../out/sun3d-2frag-keypoints
overrides:
  fragment: {poses: given, frames: 10}
