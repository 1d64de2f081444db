# The shape study's compacted state of S1 at 4000 grains with the configs' rule for the compaction
# rate: the top wall starts at 1 m/s (strain_rate = 1 m/s over the box height, 0.676 1/s at 400
# grains, 0.115 1/s at 14400; 0.214 1/s here, 0.97 m/s for the generated box's 4.54 m), where
# shape-size-4000-pentagons.yaml keeps the 400-grain rate (3.1 m/s here). Seeds 1-3, paired with
# that sweep's compaction (docs/shape-study.md).
base: bases/pentagons-compaction.yaml
set: {sample.count: 4000, stages.compaction.max_duration: 20.0}
settings:
  - {stages.compaction.strain_rate: 0.214}
replicas: {seeds: [1, 2, 3]}
