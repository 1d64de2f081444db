# The packing of the 2000-grain front (front2000-pentagons-*.yaml): configs/small/pentagons.yaml's
# compaction (bases/pentagons-compaction.yaml, the 400-grain front's and the scatter benchmark's
# packing) at 2000 pentagons. One member: cdsim sweep configs/sweeps/front2000-compaction-pentagons.yaml
base: bases/pentagons-compaction.yaml
set: {sample.count: 2000}
replicas: {seeds: [1]}
