# The shape study's wider alert distance (solver.alert 3.75e-3 m instead of the engine's
# 1.25e-3 m), the second-largest contact-construction change of S1's fabric anisotropy at 400
# grains, repeated at 2000 grains, seeds 1-3 (paired with shape-size-pentagons.yaml's 2000-grain
# members).
base: ../small/pentagons.yaml
set: {solver.tolerance: 1.666e-4, sample.count: 2000}  # the study's tolerance (docs/shape-study.md)
settings:
  - {solver.alert: 3.75e-3}
replicas: {seeds: [1, 2, 3]}
