# The camera-aligned recipe of the first shipped model (width 0.125, the
# paper's patch orientation), kept for comparison: see README "The 3DMatch descriptor".
# Correspondences are mined on the fly from fragments of the training
# scenes fused with their ground-truth poses (never the test scenes).
scenes:
  - ../scenes/train/train-01.yaml
  - ../scenes/train/train-02.yaml
  - ../scenes/train/train-03.yaml
  - ../scenes/train/train-04.yaml
validation_scenes:
  - ../scenes/train/train-05.yaml
width: 0.125            # channels 8…64, descriptor 64-d (1.0 = the paper)
iterations: 10000
batch: 32               # pairs per batch, half matches
learning_rate: 0.01     # (paper: 0.001 with momentum 0.99; this pair learned faster in 150-iteration trials: validation FPR 65.0 vs 71.2 %)
momentum: 0.9
weight_decay: 0.0005
lr_milestones: [4000, 7000, 8500]   # halve the learning rate at these iterations
lr_gamma: 0.5
margin: 1.0
augment_yaw: true       # random rotation of each training patch about the camera y axis (see src/nn/train.rs)
seed: 1
validation_pairs: 2000
validate_every: 250
checkpoint_every: 250
keep_checkpoints: true  # checkpoints/checkpoint-N.mfnet, to pick the shipped model by validation FPR
output: ../out/train-camera
