# The small demo model: same STATrack code, 64/128 inputs, narrow widths.
# Any field of tracker.config.ModelConfig may be given; unknown keys are rejected.
model:
  base: statrack_demo
  embed_dims: [24, 48, 96, 128]
  head_channels: [128, 64, 32, 32]
  template_size: 64
  search_size: 128
