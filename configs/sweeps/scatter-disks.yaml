# The scatter benchmark, S2: the same as scatter-pentagons.yaml for one compacted 400-disk
# packing (the compaction of bases/disks-compaction.yaml, seed 1: the front's start; `make
# scatter` writes it to runs/scatter/compacted-disks.h5): the baseline, the position projection
# off, and the 10 x weaker projection that halved S1's scatter. BENCHMARKS.md, "Why twins scatter".
base: bases/disks-shear-from.yaml
set:
  initial.run: ../../../runs/scatter/compacted-disks.h5
  initial.record: compaction
  stages.shear.until.eq: 0.3
settings:
  - {solver.tolerance: 1.666e-4}                              # baseline (the shape study's)
  - {solver.gap_recovery_time: 0.0}                           # no position projection
  - {solver.gap_recovery_time: 0.5}                           # projection, T 10 x longer
replicas: {seeds: [1, 2, 3, 4, 5, 6, 7, 8], perturb: 1.0e-6}
