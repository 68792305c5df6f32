# The run that produced the shipped v5 (2026-12-14): v4's recipe with the harder selection split
# held out of training as well as the four validation sequences: bike1, group3_2, truck4_1 and
# wakeboard5, the 100-frame aerial training sequences where OpenCV MIL keeps the target within
# 20 px in under 85% of frames (picked by the OpenCV trackers alone,
# docs/experiments/2026-12-14-v5-harder-split.md). configs/train/demo.yaml now resolves to the same config
# (output folder aside; a test pins it); this file stays as the first half of the recipe
# comparison, kept standalone so that a later change to demo.yaml cannot rewrite it.
# demo_lookalike_split2.yaml is this file plus the look-alike recipe.
# Reproduce: statrack train --config configs/train/demo_split2.yaml
model: statrack_demo
seed: 8
output_dir: runs/train/demo_split2
checkpoint_every: 250
log_every: 25
data:
  datasets:
    - {kind: synthetic, count: 4000, first_seed: 1000000, frames: 80, weight: 1.0}
    - {kind: rendered, count: 1500, first_seed: 2000000, frames: 80, weight: 1.5}
    - kind: otb
      root: ../shared/data/sot-train
      weight: 1.5
      exclude: [uav123_10fps_boat5, uav123_10fps_car14, uav123_10fps_person11, uavdt_S1606,
                uav123_10fps_bike1, uav123_10fps_group3_2, uav123_10fps_truck4_1,
                uav123_10fps_wakeboard5]
  samples_per_epoch: 8000
  max_gap: 40
  search_center_jitter: 3.0
  search_scale_jitter: 0.25
  num_workers: 2
loss:
  mi: adaptive
  mi_warmup_steps: 200
optim:
  batch_size: 16
  lr: 1.0e-3
  weight_decay: 1.0e-4
  epochs: 13
  lr_drop_epoch: 11
  grad_clip: 1.0
  max_minutes: 110
  cpu_bf16: true
validation:
  every: 500
