# The previous, synthetic-only 3DMatch model (matchfuse train): the paper's
# layout at width 0.125, 1 cm TDF on dense input; kept for comparison with
# the shipped model of configs/train-real.yaml (README, "The 3DMatch descriptor").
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
patch_frame: lrf        # patches in local reference frames (src/descriptor/lrf.rs), not the camera axes
iterations: 4000
batch: 32               # pairs per batch, half matches
learning_rate: 0.01     # (paper: 0.001 with momentum 0.99; this pair learned faster in 150-iteration trials: validation FPR 65.0 vs 71.2 %)
momentum: 0.9
weight_decay: 0.0005
lr_milestones: [3000]   # halve the learning rate here
lr_gamma: 0.5
margin: 1.0
augment_yaw: true       # spin each training patch about its normal (augment_spin_deg; see src/nn/train.rs)
augment_spin_deg: 15    # upright frames spin by up to ±15°, the others by any angle
seed: 1
validation_pairs: 2000
validate_every: 250
checkpoint_every: 250
keep_checkpoints: true  # checkpoints/checkpoint-N.mfnet, to pick the shipped model by validation FPR
output: ../out/train
