# Paper settings on DexYCB (256x256, ~180 M parameter generator, Adam 2e-4, 30 epochs:
# 15 constant, then linear decay to 2e-6, batch 8). Needs the dataset, MANO and the YCB models:
#   export HOGAN_DEXYCB_DIR=... HOGAN_MANO_DIR=... HOGAN_YCB_ROOT=...
# Multi-GPU: torchrun --nproc_per_node 8 train.py --config configs/dexycb.yaml optim.batch_size=4
data:
  name: dexycb
  image_size: 256
  atlas_size: 256
  hand_model: ${HOGAN_MANO_DIR}
  args: {}
  num_workers: 4
  repeats: 10
model:
  generator: {preset: paper, sampler: attention}
  discriminator: {preset: paper}
loss:
  perceptual: vgg19
optim:
  lr: 2.0e-4
  betas: [0.5, 0.999]
  batch_size: 8
  epochs: 30
  decay_start: 0.5
  final_lr: 2.0e-6
train:
  out_dir: runs/dexycb
  log_every: 50
  sample_every: 1000
  ckpt_every: 2000
