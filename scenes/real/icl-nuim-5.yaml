# 5 synthetic ICL-NUIM frames in the Redwood layout (format check only).
# Paths are relative to this file: ../../../shared/data is the shared sample
# folder beside the checkout (developers only; users point `path` at their download).
name: icl-nuim-5
source:
  dataset:
    path: ../../../shared/data/formats/RGBD
    layout: redwood
output: ../../out/icl-nuim-5
