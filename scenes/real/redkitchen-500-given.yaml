# 7-Scenes redkitchen seq-01 frames 0-499 (Kinect v1), fused into 50-frame
# fragments with the dataset's poses: the 3DMatch benchmark's redkitchen
# fragments 0-9 (`tools/bench_redkitchen` registers and scores them).
# Paths are relative to this file: ../../../shared/data is the shared sample
# folder beside the checkout (developers only; users point `path` at their download).
name: redkitchen-500-given
source:
  dataset:
    path: ../../../shared/data/redkitchen-500
output: ../../out/redkitchen-500-given
overrides:
  fragment: {poses: given}
