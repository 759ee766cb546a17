# Candidate successor of the shipped model: the same recipe at width 0.25 (channels 16…128),
# longer (12 000 iterations, ≈ 3 h on 2 cores). Not shipped until it beats
# the shipped model on validation.
# Correspondences are mined on the fly from fragments of the training
# scenes fused with their ground-truth poses (never the test scenes).
scenes:
  - ../scenes/train/train-01.yaml
  - ../scenes/train/train-02.yaml
  - ../scenes/train/train-03.yaml
  - ../scenes/train/train-04.yaml
validation_scenes:
  - ../scenes/train/train-05.yaml
width: 0.25
iterations: 12000
batch: 32               # pairs per batch, half matches
learning_rate: 0.01     # (paper: 0.001 with momentum 0.99; this pair learned faster in 150-iteration trials: validation FPR 65.0 vs 71.2 %)
momentum: 0.9
weight_decay: 0.0005
lr_milestones: [6000, 9000, 10500]
lr_gamma: 0.5
margin: 1.0
augment_yaw: true       # random rotation of each training patch about the camera y axis (see src/nn/train.rs)
seed: 1
validation_pairs: 2000
validate_every: 250
checkpoint_every: 250
keep_checkpoints: true  # checkpoints/checkpoint-N.mfnet, to pick the shipped model by validation FPR
output: ../out/train-w025
