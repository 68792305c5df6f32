# Training through the int8 weight grid (for the shipped demo model and the exact int8 path),
# measured and NOT shipped: the demo.yaml
# model fine-tuned with its spike-fed conv weights rounded onto the per-channel power-of-two
# int8 grid in every step (optim.weight_grid, training/grid_qat.py), so that the exported model
# runs bit for bit the same on the fp32 reference path and on the int8 path (tracker/int8.py).
# Same data as demo.yaml; 1,000 steps at lr 1e-4 then 1e-5. The statistics network of the MI
# loss starts afresh, hence the warm-up.
#
#   statrack train --config configs/train/demo.yaml        # the v2 model, 91.9 min
#   statrack train --config configs/train/demo_grid.yaml   # this fine-tune, ~21 min on idle cores
#
# Measured 2026-12-13 (damped post-processing): synthetic 5000-5029 71.3 / 87.4, real validation
# 37.5 / 58.0 (v2 rounded without fine-tuning: 72.0 / 88.8 and 35.9 / 51.0), but `make run` kept
# the target in view only 90.8% of frames, so the shipped model is v2 rounded with
# `statrack export --grid` (README, "The shipped demo model").
model: statrack_demo
seed: 9
init_from: runs/train/demo/model.pt
output_dir: runs/train/demo_grid
checkpoint_every: 250
log_every: 25
data:
  datasets:
    - {kind: synthetic, count: 4000, first_seed: 1000000, frames: 80, weight: 1.0}
    - {kind: rendered, count: 1500, first_seed: 2000000, frames: 80, weight: 1.5}
    - kind: otb
      root: ../shared/data/sot-train
      weight: 1.5
      exclude: [uav123_10fps_boat5, uav123_10fps_car14, uav123_10fps_person11, uavdt_S1606]
  samples_per_epoch: 8000
  max_gap: 40
  search_center_jitter: 3.0
  search_scale_jitter: 0.25
  num_workers: 2
loss:
  mi: adaptive
  mi_warmup_steps: 100
optim:
  batch_size: 16
  lr: 1.0e-4
  weight_decay: 1.0e-4
  epochs: 2
  lr_drop_epoch: 1
  grad_clip: 1.0
  max_minutes: 29
  cpu_bf16: true
  weight_grid: true
