# The shape study's baseline ensemble: configs/small/disks.yaml (the study's protocol at 400 grains)
# from six generated packings (seeds 1-6). make shape-study; docs/shape-study.md.
base: ../small/disks.yaml
set: {solver.tolerance: 1.666e-4}  # the tolerance this study was measured at (docs/shape-study.md)
replicas: {seeds: [1, 2, 3, 4, 5, 6]}
