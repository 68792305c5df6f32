# A real-footage stage on top of the shipped v5 (2026-12-18): v5's weights trained on for at
# most 82 minutes at one torch thread, on every real sequence of both clip folders except the
# real validation split (docs/experiments/2026-12-18-real-validation-split.md), with more weight
# on real footage and stronger per-axis scale (aspect) and colour jitter than v5's recipe. The
# split is the two `exclude` lists below: 6 aerial sot-train sequences v5 never trained on and
# 5 aerial sot-aerial2 sequences (no config before this one reads sot-aerial2); no video has a
# sub-sequence on both sides. v5 held out 8 sot-train sequences; the two of them outside the
# split (uav123_10fps_person11, uav123_10fps_truck4_1) are trained on here.
#
#   OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 nice -n 10 statrack train --config configs/train/demo_real.yaml
#
# init_from is the shipped checkpoint (v5 rounded onto the int8 grid); the checkpoint metadata
# records it under initialised_from. Round the result onto the grid before scoring it:
#   statrack export --checkpoint runs/train/demo_real/model.pt --grid runs/grid/demo_real.pt
# The schedule (2,500 steps, lr 3e-4, x0.1 after step 2,000) was sized from a 30-step timing
# run at one thread and no loader workers (1.8 s a step); optim.max_minutes stops it wherever
# 82 minutes end, and the metadata records the steps done.
# The statistics network of the MI loss starts afresh, hence the warm-up.
model: statrack_demo
seed: 18
init_from: tracker/weights/statrack_demo_v5.pt
output_dir: runs/train/demo_real
checkpoint_every: 250
log_every: 25
data:
  datasets:
    - {kind: synthetic, count: 4000, first_seed: 3000000, frames: 80, weight: 1.0}
    - {kind: rendered, count: 1500, first_seed: 4000000, frames: 80, weight: 1.0}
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
  num_workers: 0
loss:
  mi: adaptive
  mi_warmup_steps: 200
optim:
  batch_size: 16
  lr: 3.0e-4
  weight_decay: 1.0e-4
  epochs: 5
  lr_drop_epoch: 4
  grad_clip: 1.0
  max_minutes: 82
  cpu_bf16: true
validation:
  every: 0
