# STATrack (E-SpikeFormer-10M) with the paper's recipe (GOT-10k, LaSOT, COCO and TrackingNet;
# batch 32, AdamW, LR 6e-5, weight decay 1e-4, 300 epochs x 60,000 pairs, LR x0.1 after epoch
# 240). Set the dataset roots to
# where GOT-10k, LaSOT, COCO 2017 and TrackingNet live on your machine, or override them:
#   statrack train --config configs/train/statrack.yaml data.datasets.0.root=/data/got10k ...
# Multi-GPU: torchrun --nproc_per_node 4 -m companion.cli train --config configs/train/statrack.yaml
# (optim.batch_size is per process: 8 x 4 GPUs = the paper's batch 32).
model: statrack
seed: 0
output_dir: runs/train/statrack
checkpoint_every: 2000
log_every: 50
data:
  datasets:
    - {kind: got10k, root: data/got10k, weight: 1.0}
    - {kind: lasot, root: data/lasot, weight: 1.0}
    - {kind: coco, root: data/coco, weight: 1.0}
    - {kind: trackingnet, root: data/trackingnet, weight: 1.0}
  samples_per_epoch: 60000
  max_gap: 200
  num_workers: 8
loss:
  mi: adaptive
  lambda_base: 0.1
  beta: 0.05
  eta: 10.0
  lambda_max: 0.2
optim:
  batch_size: 32
  lr: 6.0e-5
  weight_decay: 1.0e-4
  epochs: 300
  lr_drop_epoch: 240
  grad_clip: 0.1
