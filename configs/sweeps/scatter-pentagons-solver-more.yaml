# The scatter benchmark, S1, at 5e-5: seeds 9-16 of scatter-pentagons-solver.yaml's NLGS
# relaxation 1.3, its one switch whose variance ratio (0.45 at 8 twins against the configs'
# 16) a second 8 twins could resolve; scripts/study/scatter.py pools them with it.
base: bases/pentagons-shear-from.yaml
set:
  initial.run: ../../../runs/scatter/compacted-pentagons.h5
  initial.record: compaction
  stages.shear.until.eq: 0.3
  solver.tolerance: 5.0e-5
settings:
  - {solver.relaxation: 1.3}                                  # NLGS relaxation
replicas: {seeds: [9, 10, 11, 12, 13, 14, 15, 16], perturb: 1.0e-6}
