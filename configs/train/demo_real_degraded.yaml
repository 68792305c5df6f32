# A second real-footage stage (2026-12-18): the first stage's float weights
# (configs/train/demo_real.yaml, runs/train/demo_real/model.pt) trained on for at most 82 minutes
# at one torch thread, on the same data and the same real validation split held out, with camera
# degradations the first stage lacked (training/degrade.py): motion blur, JPEG compression and a
# small rotation of the search crop. The lineage (this stage's parent and the parent's own parent,
# v5, with their recipes) is recorded under initialised_from in the checkpoint's metadata.
#
#   OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 nice -n 10 statrack train --config configs/train/demo_real.yaml
#   OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 nice -n 10 statrack train --config configs/train/demo_real_degraded.yaml
#   statrack export --checkpoint runs/train/demo_real_degraded/model.pt --grid runs/grid/demo_real_degraded.pt
#
# docs/experiments/2026-12-18-degraded-real-stage.md has the decision rule, written before the run,
# and the result: real split 35.2 / 58.6 against its parent's 41.0 / 66.7 (person9 lost); not picked.
model: statrack_demo
seed: 19
init_from: runs/train/demo_real/model.pt
output_dir: runs/train/demo_real_degraded
checkpoint_every: 250
log_every: 25
data:
  datasets:
    - {kind: synthetic, count: 4000, first_seed: 5000000, frames: 80, weight: 1.0}
    - {kind: rendered, count: 1500, first_seed: 6000000, frames: 80, weight: 1.0}
    - kind: otb
      root: ../shared/data/sot-train
      weight: 1.5
      exclude: [uav123_10fps_boat5, uav123_10fps_car14, uavdt_S1606, uav123_10fps_bike1,
                uav123_10fps_wakeboard5, uav123_10fps_group3_2]
    - kind: otb
      root: ../shared/data/sot-aerial2
      weight: 0.6
      exclude: [uav123_10fps_boat9, uav123_10fps_person9, dtb70_Animal3, dtb70_BMX3, dtb70_Yacht2]
  samples_per_epoch: 8000
  max_gap: 40
  search_center_jitter: 3.0
  search_scale_jitter: 0.32
  grayscale_prob: 0.1
  brightness_jitter: 0.3
  motion_blur_prob: 0.2
  motion_blur_max_px: 9
  jpeg_prob: 0.3
  jpeg_quality: [30, 90]
  search_rotation_prob: 0.3
  search_rotation_deg: 8.0
  num_workers: 0
loss:
  mi: adaptive
  mi_warmup_steps: 200
optim:
  batch_size: 16
  lr: 2.0e-4
  weight_decay: 1.0e-4
  epochs: 5
  lr_drop_epoch: 4
  grad_clip: 1.0
  max_minutes: 82
  cpu_bf16: true
validation:
  every: 0
