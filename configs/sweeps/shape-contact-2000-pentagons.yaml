# The shape study's contact-construction knobs with the largest changes of S1's fabric anisotropy
# at 400 grains, repeated at 2000 grains, seeds 1-3 (paired with shape-size-pentagons.yaml's
# 2000-grain members): the edge-to-edge test (solver.parallel_tolerance 1e-4 rad instead of 1e-3)
# and the wider alert distance (solver.alert 3.75e-3 m instead of the engine's 1.25e-3).
base: ../small/pentagons.yaml
set: {solver.tolerance: 1.666e-4, sample.count: 2000}  # the study's tolerance (docs/shape-study.md)
settings:
  - {solver.parallel_tolerance: 1.0e-4}
  - {solver.alert: 3.75e-3}
replicas: {seeds: [1, 2, 3]}
