# A continuation of the first real-footage stage with hard negatives (2026-12-18):
# demo_real_continued.yaml exactly (the first stage's float weights, at most 82 minutes, the same
# schedule, seed and data, the real validation split held out), with another sequence's target
# pasted beside the target in the search crop of 30% of the real samples
# (training/distractors.py). Beside demo_real_continued it says what the pasted distractors do.
#
#   OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 nice -n 10 statrack train --config configs/train/demo_real.yaml
#   OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 nice -n 10 statrack train --config configs/train/demo_real_distractors.yaml
#   statrack export --checkpoint runs/train/demo_real_distractors/model.pt --grid runs/grid/demo_real_distractors.pt
#
# docs/experiments/2026-12-18-continued-real-stage.md has the decision rule, written before the run,
# and the result: real split 40.06 / 69.31 against v6's 41.02 / 66.72 (preferred by the rule), but
# mission scorecards 10 / 20 demo and 8 / 20 random against v6's 13 and 10, so not shipped.
base: demo_real_continued.yaml
output_dir: runs/train/demo_real_distractors
data:
  distractor_paste_prob: 0.3
  distractor_paste_kinds: [otb]
