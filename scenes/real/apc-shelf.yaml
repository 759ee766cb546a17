# APC 2016 shelf bin, 15 RealSense views with robot-calibrated poses.
# Paths are relative to this file: ../../../shared/data is the shared sample
# folder beside the checkout (developers only; users point `path` at their download).
name: apc-shelf
source:
  dataset:
    path: ../../../shared/data/apc-shelf/scene-0000
    layout: apc
output: ../../out/apc-shelf
