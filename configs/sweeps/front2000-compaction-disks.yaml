# The packing of the 2000-grain front for S2 (front2000-disks-*.yaml): configs/small/disks.yaml's
# compaction (bases/disks-compaction.yaml, the 400-grain front's and the scatter benchmark's
# packing) at 2000 disks. One member: cdsim sweep configs/sweeps/front2000-compaction-disks.yaml
base: bases/disks-compaction.yaml
set: {sample.count: 2000}
replicas: {seeds: [1]}
