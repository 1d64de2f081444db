# The shape study's knobs on S1 (docs/shape-study.md) at 400 grains, each alone against configs/small/pentagons.yaml,
# seeds 1-4 (paired with shape-seeds-pentagons.yaml's first four): Moreau's gap law alone (no
# projection of the penetrations), and a loading rate of 5 cm/s instead of 1 cm/s.
base: ../small/pentagons.yaml
set: {solver.tolerance: 1.666e-4}  # the tolerance this study was measured at (docs/shape-study.md)
settings:
  - {solver.gap_recovery_time: 0.0}
  - {stages.shear.velocity: 0.05}
replicas: {seeds: [1, 2, 3, 4]}
