# The shape study's compacted state of S1 at full size: the compaction of configs/pentagons.yaml
# (14400 grains, its compaction rate, cap and output interval) alone, at the study's tolerance
# 1.666e-4, seeds 1-3 (about 50 CPU minutes each; docs/shape-study.md).
base: bases/pentagons-compaction.yaml
set: {sample.count: 14400, stages.compaction.strain_rate: 0.115, stages.compaction.max_duration: 20.0, output.every: 500}
replicas: {seeds: [1, 2, 3]}
