# The shipped demo model (tracker/weights/statrack_demo.pt): statrack_demo (64/128 inputs,
# narrow widths) trained from scratch on this 2-core CPU in under 2 hours, on generated sequences (synthetic textures and
# sim_bridge follow-me renders) plus the real sot-train sequences except eight aerial ones: the
# four kept for validation (the same four the README's `statrack eval --dataset sot-train`
# scores) and the harder selection split (bike1, group3_2, truck4_1, wakeboard5), on which
# recipes are compared unseen (docs/experiments/2026-12-14-v5-harder-split.md).
#
#   statrack train --config configs/train/demo.yaml
#
# optim.max_minutes caps the wall time: the schedule has 6,500 steps (13 epochs, lr x0.1 after
# step 5,500) and the cap stops it wherever 110 minutes end; the checkpoint's metadata records
# the steps actually done. The shipped v5 is this recipe's run through demo_split2.yaml (the
# same resolved config): the cap stopped it at step 6,050 with the cores shared for its first
# 20 minutes, and `--resume` took it to 6,500 in 9 more minutes (119 min in all). Validation
# every 500 steps (seeds 6000-6009) draws the learning curve and keeps best.pt; it does not
# change the training stream. optim.cpu_bf16 runs the steps under bf16 autocast (AMX): spike
# counts k/4 are exact in bf16, and a step is about 1.3x faster.
model: statrack_demo
seed: 8
output_dir: runs/train/demo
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
