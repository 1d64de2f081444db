# The shape study's compacted state of S1 at 1000 and 2000 grains with the configs' rule for the
# compaction rate: the top wall starts at 1 m/s (strain_rate = 1 m/s over the generated box's
# height, 0.426 1/s at 1000 grains, 0.311 1/s at 2000), where shape-compaction-pentagons.yaml and
# shape-size-pentagons.yaml keep the 400-grain rate (0.676 1/s: 1.6 and 2.2 m/s there). Seeds
# 1-3, paired with those sweeps' packings of the same seeds (docs/shape-study.md).
base: bases/pentagons-compaction.yaml
set: {stages.compaction.max_duration: 20.0}
settings:
  - {sample.count: 1000, stages.compaction.strain_rate: 0.426}
  - {sample.count: 2000, stages.compaction.strain_rate: 0.311}
replicas: {seeds: [1, 2, 3]}
