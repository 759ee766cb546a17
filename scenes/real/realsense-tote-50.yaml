# RealSense, 50 close-range frames of a tote; poses relative to the first frame.
# Paths are relative to this file: ../../../shared/data is the shared sample
# folder beside the checkout (developers only; users point `path` at their download).
name: realsense-tote-50
source:
  dataset:
    path: ../../../shared/data/realsense-tote-50
pipeline: ../../configs/close-range.yaml
output: ../../out/realsense-tote-50
