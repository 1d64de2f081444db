# The scatter benchmark, S1: the switches scatter-pentagons.yaml's engine had no key for (the
# warm start, the gap law, the edge-to-edge pair's points); the same
# start, twins and shear as scatter-pentagons.yaml, whose baseline they compare with
# (scripts/scatter.py runs/sweeps/scatter-pentagons+runs/sweeps/scatter-pentagons-switches).
base: bases/pentagons-shear-from.yaml
set:
  initial.run: ../../../runs/scatter/compacted-pentagons.h5
  initial.record: compaction
  stages.shear.until.eq: 0.3
settings:
  - {solver.warm_start: false}                                # every solve from zero impulses
  - {solver.open_gap_term: false}                             # Moreau's law alone
  - {solver.edge_edge_points: 1}                              # one point at the overlap's centre
replicas: {seeds: [1, 2, 3, 4, 5, 6, 7, 8], perturb: 1.0e-6}
