# 7-Scenes redkitchen seq-01 frames 0-499 (Kinect v1): the full pipeline with
# our own tracking (the dataset's poses only score the result: ATE, true and
# wrong loop closures). 10 fragments of 50 frames = the 3DMatch benchmark's
# redkitchen fragments 0-9, with loop closures between non-adjacent ones.
# Paths are relative to this file: ../../../shared/data is the shared sample
# folder beside the checkout (developers only; users point `path` at their download).
name: redkitchen-500
source:
  dataset:
    path: ../../../shared/data/redkitchen-500
output: ../../out/redkitchen-500
