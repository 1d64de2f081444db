# The front's tighter reference at 2000 grains, S2: NNCG to the quad tolerance 2e-5 with a cap
# of 5000 sweeps (the S1 reference, front2000-pentagons-tight.yaml), on the same start, twins
# and shear as front2000-disks-configs.yaml.
base: bases/disks-shear-from.yaml
set:
  initial.run: ../../../runs/sweeps/front2000-compaction-disks/members/s000-r00.h5
  initial.record: compaction
  stages.shear.until.eq: 0.3
settings:
  - {solver.method: nncg, solver.tolerance: 2.0e-5, solver.max_iterations: 5000}
replicas: {seeds: [1, 2, 3, 4], perturb: 1.0e-6}
