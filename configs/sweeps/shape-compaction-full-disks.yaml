# The shape study's compacted state of S2 at full size: the compaction of configs/disks.yaml
# (10000 grains, its compaction rate, cap and output interval) alone, at the study's tolerance
# 1.666e-4, seeds 1-3 (about 5 CPU minutes each; docs/shape-study.md).
base: bases/disks-compaction.yaml
set: {sample.count: 10000, stages.compaction.strain_rate: 0.139, stages.compaction.max_duration: 20.0, output.every: 500}
replicas: {seeds: [1, 2, 3]}
