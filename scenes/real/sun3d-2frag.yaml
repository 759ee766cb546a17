# SUN3D, two real 50-frame chunks of one office (3DMatch RGB-D layout).
# Paths are relative to this file: ../../../shared/data is the shared sample
# folder beside the checkout (developers only; users point `path` at their download).
name: sun3d-2frag
source:
  dataset:
    path: ../../../shared/data/sun3d-2frag
    layout: 3dmatch
output: ../../out/sun3d-2frag
