# The front at 2000 grains, S1, the configs' solve (NLGS to quad 5e-5, cap 2000): twins of one
# compacted 2000-pentagon packing (front2000-compaction-pentagons.yaml), every grain moved by
# 1e-6 d, sheared at 1 cm/s, dt 1e-3, to eq 0.3; residual state eq >= 0.2, as the 400-grain
# scatter benchmark (scatter-pentagons-configs.yaml). Against front2000-pentagons-tight.yaml;
# scripts/study/scatter.py prints the table; BENCHMARKS.md, "The front at 2000 grains".
base: bases/pentagons-shear-from.yaml
set:
  initial.run: ../../../runs/sweeps/front2000-compaction-pentagons/members/s000-r00.h5
  initial.record: compaction
  stages.shear.until.eq: 0.3
  solver.tolerance: 5.0e-5
replicas: {seeds: [1, 2, 3, 4], perturb: 1.0e-6}
