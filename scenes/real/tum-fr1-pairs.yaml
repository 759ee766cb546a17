# TUM fr1/xyz frame pairs with motion-capture ground truth.
# Paths are relative to this file: ../../../shared/data is the shared sample
# folder beside the checkout (developers only; users point `path` at their download).
name: tum-fr1-pairs
source:
  dataset:
    path: ../../../shared/data/tum-fr1-pairs
    layout: tum-pairs
output: ../../out/tum-fr1-pairs
