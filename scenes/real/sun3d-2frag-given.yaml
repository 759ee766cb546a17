# SUN3D two-chunk sample with fragments built from the given SfM poses
# (as 3DMatch built its benchmark), for comparison with our tracking.
name: sun3d-2frag-given
source:
  dataset:
    path: ../../../shared/data/sun3d-2frag
    layout: 3dmatch
output: ../../out/sun3d-2frag-given
overrides:
  fragment: {poses: given}
