# An experiment for choosing between recipes on real footage, not the shipped model: the
# look-alike recipe (as in demo_lookalike_select.yaml: half of the synthetic clips with a
# look-alike shadowing the target, real sequences weighted 2.5) on demo_split2.yaml, which is v4's
# recipe and schedule with the harder selection split held out as well as the four validation
# sequences: bike1, group3_2, truck4_1 and wakeboard5, the 100-frame aerial training sequences
# where OpenCV MIL keeps the target within 20 px in under 85% of frames (picked by the OpenCV
# trackers alone, docs/experiments/2026-12-14-lookalike-harder-split.md). Everything not written here is
# demo_split2's, so the pair differs only in the recipe.
# Reproduce: statrack train --config configs/train/demo_lookalike_split2.yaml
base: demo_split2.yaml
output_dir: runs/train/demo_lookalike_split2
data.datasets.0.near_distractor: 0.5
data.datasets.2.weight: 2.5
