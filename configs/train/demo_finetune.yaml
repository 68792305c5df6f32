# Measured and NOT shipped (README, "Tried and not shipped: a second stage"): a second stage for
# the shipped demo model, the demo.yaml model (5,000 steps, 91.9 min) trained on for at most 28
# more minutes, so that both stages together stay inside the 2-hour CPU budget. Run 2026-12-13
# (1,454 steps in 28 min, commit 01e80d7), rounded onto the grid with `statrack export --grid`:
# synthetic 5000-5029 71.8 / 87.7 (shipped 72.0 / 88.8), real validation 36.8 / 53.8 (35.9 / 51.0).
#
# Why it was tried: the demo.yaml run was still improving when its schedule ended (training IoU +0.02 to
# +0.04 per epoch at lr 1e-3), so this stage trains on at 3e-4 (x0.1 after step 1,000), with
# more weight on the real sot-train sequences (2.0 instead of 1.5) and a quarter of the synthetic
# clips given a look-alike that shadows the target (data.datasets.0.near_distractor), the two
# failure modes the validation sequences show: boxes that grow over the background on real
# footage, and jumps to a look-alike. The validation sequences stay excluded.
#
#   statrack train --config configs/train/demo.yaml && statrack train --config configs/train/demo_finetune.yaml
#
# The statistics network of the MI loss starts afresh, hence the warm-up.
model: statrack_demo
seed: 10
init_from: runs/train/demo/model.pt
output_dir: runs/train/demo_finetune
checkpoint_every: 250
log_every: 25
data:
  datasets:
    - {kind: synthetic, count: 4000, first_seed: 3000000, frames: 80, weight: 1.0, near_distractor: 0.25}
    - {kind: rendered, count: 1500, first_seed: 4000000, frames: 80, weight: 1.5}
    - kind: otb
      root: ../shared/data/sot-train
      weight: 2.0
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
  lr: 3.0e-4
  weight_decay: 1.0e-4
  epochs: 3
  lr_drop_epoch: 2
  grad_clip: 1.0
  max_minutes: 28
  cpu_bf16: true
