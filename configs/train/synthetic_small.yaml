# A few minutes on a 2-core CPU: the tiny model on generated sequences. Shows the pipeline
# end to end (sampler, processing, AMIM, checkpoints); not a useful tracker.
model: statrack_tiny
seed: 0
output_dir: runs/train/synthetic_small
checkpoint_every: 50
log_every: 5
data:
  datasets:
    - {kind: synthetic, count: 500, first_seed: 100000, frames: 60}
  samples_per_epoch: 1600
  max_gap: 30
  num_workers: 2
loss:
  mi: adaptive
  mi_warmup_steps: 20
optim:
  batch_size: 16
  lr: 1.0e-3
  weight_decay: 1.0e-4
  epochs: 1
  lr_drop_epoch: 1
  grad_clip: 1.0
