# The state of the solver's accuracy at 2000 grains (scripts/bench/horizon.py; BENCHMARKS.md,
# "A short stretch of the shear"): configs/small/disks.yaml at 2000 grains with the solver it had
# then (NLGS to quad 5e-5, cap 2000; the disks' configs take 1.666e-4 since),
# compacted, then sheared to eq 0.1 with a record every 500 steps, so that a stretch can start
# from a record of the shear. One member: cdsim sweep configs/sweeps/horizon-disks-2000.yaml.
base: ../small/disks.yaml
set:
  sample.count: 2000
  stages.shear.until.eq: 0.1
  output.every: 500
  solver.tolerance: 5.0e-5
