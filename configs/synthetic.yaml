# The embedded default: HOGAN on the synthetic hand-object set, sized for a CPU.
# python train.py --config configs/synthetic.yaml   (generates the dataset on first use)
data:
  name: synthetic
  image_size: 128
  atlas_size: 128
  args:
    seed: 0
    num_train_sequences: 48
    num_test_sequences: 8
    frames_per_sequence: 16
  num_workers: 1
  repeats: 16          # pairs per sequence and epoch (one per frame)
model:
  generator: {preset: cpu, sampler: attention}
  discriminator: {preset: cpu}
loss:
  perceptual: auto     # vgg19 when its weights are in the torch hub cache, else discriminator features
optim:
  lr: 2.0e-4
  betas: [0.5, 0.999]
  batch_size: 4
  epochs: 30
  decay_start: 0.5
  final_lr: 2.0e-6
train:
  out_dir: runs/synthetic
  seed: 0
  log_every: 20
  sample_every: 200
  ckpt_every: 500
