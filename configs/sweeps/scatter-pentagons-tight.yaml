# A tighter solve of the scatter benchmark's S1 twins: NNCG (solver.method: nncg) to the
# quad tolerance 2e-5 with a cap of 5000 sweeps, against the configs' NLGS at 5e-5
# (scatter-pentagons-configs.yaml: the same start, twins and shear; the front's packing,
# front-pentagons.yaml). Is the configs' solve converged in the ensemble's residual state?
# scripts/study/scatter.py prints the table; BENCHMARKS.md, "Why twins scatter".
base: bases/pentagons-shear-from.yaml
set:
  initial.run: ../../../runs/scatter/compacted-pentagons.h5
  initial.record: compaction
  stages.shear.until.eq: 0.3
settings:
  - {solver.method: nncg, solver.tolerance: 2.0e-5, solver.max_iterations: 5000}
replicas: {seeds: [1, 2, 3, 4, 5, 6, 7, 8], perturb: 1.0e-6}
