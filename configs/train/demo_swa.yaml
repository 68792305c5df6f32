# Measured and NOT shipped (docs/experiments/2026-12-15-weight-averaging.md): run
# 2026-12-15 from commit 5b7ce9e, stopped by the cap at step 680 (22 snapshots); rounded onto the
# grid it scored below v5 on the harder split (22.3 / 50.2 against 33.0 / 77.9) and on both
# held-out seed sets, so by the rule written before the run v5 stays.
#
# A weight-averaging stage for the demo model: v5 (the shipped
# tracker/weights/statrack_demo.pt, which demo.yaml trained) trained on for 800 more steps at a
# constant lr of 3e-4, keeping the mean of its weights every 25 steps from step 150 on (27
# snapshots; stochastic weight averaging, torch.optim.swa_utils), with BatchNorm statistics
# recomputed for the mean on 40 fresh training batches. Same data and held-out sequences as
# demo.yaml, another stream of training pairs (seed 11).
#
#   statrack train --config configs/train/demo.yaml && \
#   statrack train --config configs/train/demo_swa.yaml init_from=runs/train/demo/model.pt
#
# Why: two seeds of v5's recipe land 5-10 AUC points apart on held-out data
# (docs/experiments/2026-12-15-weight-averaging.md), and its validation curve moves by several points between
# checkpoints 500 steps apart, so a single set of final weights is a draw from a wide spread.
# The mean of weights along one trajectory is the usual way to land nearer its centre (flatter
# minimum, better generalisation) at the cost of a few minutes. The two stages together take
# about 2 hours on this CPU with idle cores (6,500 steps at about 0.97 s plus 800 here).
base: demo.yaml
seed: 11
init_from: tracker/weights/statrack_demo_v5.pt
output_dir: runs/train/demo_swa
data:
  samples_per_epoch: 6400
loss:
  mi_warmup_steps: 100  # the statistics network of the MI loss starts afresh
optim:
  lr: 3.0e-4
  epochs: 2
  lr_drop_epoch: 2  # no drop: SWA averages along a constant learning rate
  max_minutes: 16
  swa_start_step: 150
  swa_every: 25
  swa_bn_batches: 40
validation:
  every: 200
