# The shape study's largest knob on S1 at 400 grains, the looser generated start (lattice at solid
# fraction 0.15 instead of the densest the generator places, 0.272), repeated at 2000 grains,
# seeds 1-3 (paired with shape-size-pentagons.yaml's 2000-grain members); docs/shape-study.md.
base: ../small/pentagons.yaml
set: {solver.tolerance: 1.666e-4, sample.count: 2000}  # the study's tolerance (docs/shape-study.md)
settings:
  - {sample.packing_fraction: 0.15}
replicas: {seeds: [1, 2, 3]}
