# The front at 2000 grains, S2, the disks' configs' solve (NLGS to quad 1.666e-4, cap 2000):
# twins of one compacted 2000-disk packing (front2000-compaction-disks.yaml), every grain moved
# by 1e-6 d, sheared at 1 cm/s, dt 1e-3, to eq 0.3; residual state eq >= 0.2. Against
# front2000-disks-tight.yaml; scripts/study/scatter.py prints the table (make front2000).
base: bases/disks-shear-from.yaml
set:
  initial.run: ../../../runs/sweeps/front2000-compaction-disks/members/s000-r00.h5
  initial.record: compaction
  stages.shear.until.eq: 0.3
replicas: {seeds: [1, 2, 3, 4], perturb: 1.0e-6}
