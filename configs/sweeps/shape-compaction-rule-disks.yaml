# The shape study's compacted state of S2 at 1000, 2000 and 4000 grains with the configs' rule for
# the compaction rate: the top wall starts at 1 m/s (strain_rate = 1 m/s over the generated box's
# height, 0.426, 0.311 and 0.220 1/s), where shape-compaction-disks.yaml and the sized sweeps keep
# the 400-grain rate (0.676 1/s). Seeds 1-3, paired with those sweeps' packings of the same seeds
# (docs/shape-study.md).
base: bases/disks-compaction.yaml
set: {stages.compaction.max_duration: 20.0}
settings:
  - {sample.count: 1000, stages.compaction.strain_rate: 0.426}
  - {sample.count: 2000, stages.compaction.strain_rate: 0.311}
  - {sample.count: 4000, stages.compaction.strain_rate: 0.220}
replicas: {seeds: [1, 2, 3]}
