# An experiment for choosing between recipes on real footage, not the shipped model:
# configs/train/demo_lookalike.yaml on v4's schedule (13 epochs, lr x0.1 after step 5,500,
# validation every 500 steps) with four more aerial sot-train sequences held out of training
# (wakeboard4, car10, group2_2, uavdt_S1301: water, car, people and UAVDT, one for each kind
# in the four validation sequences). Those four are the selection split: the recipe is
# judged on them against the shipped v4, which trained on them, so a win there is a win
# against the odds. Reproduce: statrack train --config configs/train/demo_lookalike_select.yaml
model: statrack_demo
seed: 8
output_dir: runs/train/demo_lookalike_select
checkpoint_every: 250
log_every: 25
data:
  datasets:
    - {kind: synthetic, count: 4000, first_seed: 1000000, frames: 80, weight: 1.0, near_distractor: 0.5}
    - {kind: rendered, count: 1500, first_seed: 2000000, frames: 80, weight: 1.5}
    - kind: otb
      root: ../shared/data/sot-train
      weight: 2.5
      exclude: [uav123_10fps_boat5, uav123_10fps_car14, uav123_10fps_person11, uavdt_S1606,
                uav123_10fps_wakeboard4, uav123_10fps_car10, uav123_10fps_group2_2, uavdt_S1301]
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
