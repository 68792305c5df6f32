# A plain continuation of the first real-footage stage (2026-12-18): the second stage
# (demo_real_degraded.yaml) exactly, seed, schedule and data included, with the camera
# degradations off. That stage lost to its parent on the real validation split; this one says
# whether the loss came from the degradations or from training on at all. Its parent is the
# first stage's float weights, which rounded onto the grid are the shipped v6.
#
#   OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 nice -n 10 statrack train --config configs/train/demo_real.yaml
#   OMP_NUM_THREADS=1 MKL_NUM_THREADS=1 nice -n 10 statrack train --config configs/train/demo_real_continued.yaml
#   statrack export --checkpoint runs/train/demo_real_continued/model.pt --grid runs/grid/demo_real_continued.pt
#
# docs/experiments/2026-12-18-continued-real-stage.md has the decision rule, written before the run.
base: demo_real_degraded.yaml
output_dir: runs/train/demo_real_continued
data:
  motion_blur_prob: 0.0
  jpeg_prob: 0.0
  search_rotation_prob: 0.0
