# The shape study's sample size: S2 at 1000 and 2000 grains (configs/small/disks.yaml otherwise), seeds 1-3.
base: ../small/disks.yaml
set: {solver.tolerance: 1.666e-4}  # the tolerance this study was measured at (docs/shape-study.md)
settings:
  - {sample.count: 1000}
  - {sample.count: 2000}
replicas: {seeds: [1, 2, 3]}
