# The shape study's contact-construction knob with the largest change of S1's fabric anisotropy
# at 400 grains, repeated at 2000 grains, seeds 1-3 (paired with shape-size-pentagons.yaml's
# 2000-grain members): the edge-to-edge test (solver.parallel_tolerance 1e-4 rad instead of 1e-3).
# The wider alert distance at 2000 grains is shape-alert-2000-pentagons.yaml.
base: ../small/pentagons.yaml
set: {solver.tolerance: 1.666e-4, sample.count: 2000}  # the study's tolerance (docs/shape-study.md)
settings:
  - {solver.parallel_tolerance: 1.0e-4}
replicas: {seeds: [1, 2, 3]}
