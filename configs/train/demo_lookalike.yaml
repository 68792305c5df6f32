# An experiment, not the shipped model: configs/train/demo.yaml with half of the synthetic clips
# given a look-alike that shadows the target (data.datasets.0.near_distractor: 0.5) and the real
# sot-train sequences weighted 2.5 instead of 1.5. Trained 2026-12-13 (5,000 steps, 90 min on
# the 2-core CPU, commit b66b4c5); measured with the default (damped) post-processing:
#   4 real validation sequences: AUC 35.5 / precision 64.5   (shipped v2: 36.2 / 51.0)
#   synthetic seeds 6000-6029:   AUC 49.1 / precision 73.1   (shipped v2: 71.2 / 88.8)
# Real precision rose (boat5 13 -> 37, S1606 13 -> 48) but the synthetic benchmark fell far, so
# it was not shipped. Reproduce: statrack train --config configs/train/demo_lookalike.yaml
# Run again 2026-12-14 on v4's schedule (optim.epochs=13 optim.lr_drop_epoch=11, 6,500 steps,
# 106 min): real 44.9 / 85.2 (v4 36.6 / 53.0), synthetic 6000-6029 67.4 / 88.5 (v4 74.0 / 89.7);
# the same trade as the first run, so still not shipped (README, "a retrain for discrimination").
model: statrack_demo
seed: 8
output_dir: runs/train/demo_lookalike
checkpoint_every: 250
log_every: 25
data:
  datasets:
    - {kind: synthetic, count: 4000, first_seed: 1000000, frames: 80, weight: 1.0, near_distractor: 0.5}
    - {kind: rendered, count: 1500, first_seed: 2000000, frames: 80, weight: 1.5}
    - kind: otb
      root: ../shared/data/sot-train
      weight: 2.5
      exclude: [uav123_10fps_boat5, uav123_10fps_car14, uav123_10fps_person11, uavdt_S1606]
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
  epochs: 10
  lr_drop_epoch: 8
  grad_clip: 1.0
  max_minutes: 110
  cpu_bf16: true
