# The shape study's compacted state of S1 (docs/shape-study.md, "The compacted state's isotropy"):
# the compaction of configs/small/pentagons.yaml alone at 400 and 1000 grains, seeds 1-12 (at 400
# grains seeds 1-6 are the packings of shape-seeds-pentagons.yaml at its compaction's end),
# and at 400 grains a slower homothetic phase (strain_rate 0.2 1/s against 0.676, with a longer
# cap): does a slower compaction lock in less shear stress?
base: bases/pentagons-compaction.yaml
settings:
  - {sample.count: 400}
  - {sample.count: 1000}
  - {sample.count: 400, stages.compaction.strain_rate: 0.2, stages.compaction.max_duration: 20.0}
replicas: {seeds: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12]}
