# The shape study's sample size: S2 at 4000 grains (configs/small/disks.yaml otherwise), seeds 1-3.
base: ../small/disks.yaml
set: {solver.tolerance: 1.666e-4}  # the tolerance this study was measured at (docs/shape-study.md)
settings:
  - {sample.count: 4000}
replicas: {seeds: [1, 2, 3]}
