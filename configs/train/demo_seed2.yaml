# A second run of the shipped recipe, not a new recipe: demo.yaml with another seed, which
# changes the initial weights and the stream of training pairs and nothing else (same data,
# same schedule, same 110-minute cap). It measures how far two runs of one recipe land apart,
# which the earlier decisions could not see (one run per recipe), and it is a candidate for the
# shipped model under the rule in docs/experiments/2026-12-14-second-seed.md ("A second seed of v5's recipe"),
# written before the run ended.
# Reproduce: statrack train --config configs/train/demo_seed2.yaml
base: demo.yaml
seed: 9
output_dir: runs/train/demo_seed2
