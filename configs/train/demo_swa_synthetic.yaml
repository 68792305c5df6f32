# Measured and NOT shipped (2026-12-15, commit 7572bc0, capped at step 655): harder split 17.0 /
# 53.9 against v5's 33.0 / 77.9, so v5 stays; docs/experiments/2026-12-15-weight-averaging.md has the figures.
#
# An ablation of demo_swa.yaml (docs/experiments/2026-12-15-weight-averaging.md): the
# same averaging stage from v5 on the generated sequences only (synthetic and sim_bridge renders,
# no real sot-train sequences). demo_swa.yaml's stage left the held-out seeds level and the
# harder split (unseen real) far lower; this run says whether re-fitting the 24 real training
# sequences is what cost it, or the extra steps at 3e-4 themselves. Same decision rule as
# demo_swa.yaml.
#
#   statrack train --config configs/train/demo_swa_synthetic.yaml
base: demo_swa.yaml
output_dir: runs/train/demo_swa_synthetic
data:
  datasets:
    - {kind: synthetic, count: 4000, first_seed: 1000000, frames: 80, weight: 1.0}
    - {kind: rendered, count: 1500, first_seed: 2000000, frames: 80, weight: 1.5}
