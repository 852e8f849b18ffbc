# A smoke run: a few steps at 64x64 on a tiny synthetic set (about a minute on 2 CPU cores).
data:
  name: synthetic
  image_size: 64
  atlas_size: 64
  obj_max_faces: 600
  repeats: 4
  bg_dilate: 1
  bg_known: source
  hole_fill: telea
  hand_fill: telea
  args:
    seed: 0
    image_size: 64
    num_train_sequences: 3
    num_test_sequences: 2
    frames_per_sequence: 4
    texture_size: 64
    obj_max_faces: 600
    num_test_pairs: 8
model:
  generator: {preset: cpu, base_channels: 8, max_channels: 32, n_res: 2, n_spade_res: 1, spade_hidden: 16, sampler_hidden: 16}
  discriminator: {preset: cpu, base_channels: 8, max_channels: 32, n_down: 3}
loss:
  perceptual: dfeat
  lambda_l1: 10.0
  lambda_hole: 10.0
optim:
  batch_size: 2
  epochs: 1
train:
  out_dir: runs/synthetic_tiny
  max_steps: 6
  log_every: 2
  sample_every: 3
  ckpt_every: 3
