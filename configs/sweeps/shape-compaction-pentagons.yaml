# The shape study's compacted state of S1 (docs/shape-study.md, "The compacted state's isotropy"):
# the compaction of configs/small/pentagons.yaml alone at 400 and 1000 grains, seeds 1-12 (at 400
# grains seeds 1-6 are the packings of shape-seeds-pentagons.yaml at its compaction's end).
base: bases/pentagons-compaction.yaml
settings:
  - {sample.count: 400}
  - {sample.count: 1000}
replicas: {seeds: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12]}
