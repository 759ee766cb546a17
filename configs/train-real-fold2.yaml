# Cross-validation fold for the real benchmark (not the shipped model):
# trained on the shipped model's two test scenes, so that a model which
# never saw them scores the other five SUN3D scenes of the 3DMatch
# benchmark. The final checkpoint is used (no checkpoint is picked on the
# validation scene, which therefore also serves as a test scene).
#
# Split (by scene, never by fragment):
#   train       hotel_umd/maryland_hotel3, mit_lab_hj        (+ scenes/train/train-01..04)
#   validation  hotel_umd/maryland_hotel1 (monitored only)   (+ scenes/train/train-05)
#   test        home_at, home_md, hotel_uc, mit_76_studyroom, hotel_umd/maryland_hotel1
#
# Paths are relative to this file: ../../shared/data is the shared sample
# folder beside the checkout (developers only).
fragment_sets:
  - ../../shared/data/3dmatch-test-2.5cm/sun3d-hotel_umd-maryland_hotel3
  - ../../shared/data/3dmatch-test-2.5cm/sun3d-mit_lab_hj-lab_hj_tea_nov_2_2012_scan1_erika
validation_fragment_sets:
  - ../../shared/data/3dmatch-test-2.5cm/sun3d-hotel_umd-maryland_hotel1
scenes:
  - ../scenes/train/train-01.yaml
  - ../scenes/train/train-02.yaml
  - ../scenes/train/train-03.yaml
  - ../scenes/train/train-04.yaml
validation_scenes:
  - ../scenes/train/train-05.yaml
real_fraction: 0.75     # of each batch's matches; the rest from the synthetic rooms
# The compact layout (src/nn/mod.rs): 30 → conv 8 → pool → conv 16 → pool
# → conv 64 → conv 64 → pool → 64-d, 13.4 M multiply-adds per patch.
channels: [8, 16, 64, 64]
pools: [0, 1, 3]
patch:
  voxel_m: 0.015        # 30 voxels span 45 cm
  density_m: 0.025      # every cloud voxel-downsampled to 2.5 cm first (src/descriptor/patch.rs)
patch_frame: lrf
loss: hardest           # FCGF's hardest-in-batch contrastive (src/nn/train.rs)
iterations: 3000
batch: 64               # matches per batch; each patch's negative is the hardest of the others
learning_rate: 0.01
momentum: 0.9
weight_decay: 0.0005
lr_milestones: [2000, 2600]
lr_gamma: 0.5
margin: 1.0
augment_yaw: true
augment_spin_deg: 15
seed: 1
validation_pairs: 2000
validate_every: 250
checkpoint_every: 250
keep_checkpoints: true
output: ../out/train-real-fold2
