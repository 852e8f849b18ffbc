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
  bg_dilate: 1         # seam band: none, the synthetic masks are exact (real data: 3-9)
  bg_known: source     # the background stream knows everything the source shows as background
  hole_fill: telea     # the hole starts from OpenCV TELEA inpainting; the stream learns a change
  hand_fill: telea     # hand texels unseen in the source: TELEA in atlas space before the hand stream
  num_workers: 1
  repeats: 16          # pairs per sequence and epoch (one per frame)
model:
  generator: {preset: cpu, sampler: attention}
  discriminator: {preset: cpu}
loss:
  perceptual: auto     # vgg19 when its weights are in the torch hub cache, else discriminator features
  lambda_l1: 10.0      # L1 on the generated target (not in the paper's Eq. 10)
  lambda_hole: 10.0    # self-supervised background holes (not in the paper)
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
