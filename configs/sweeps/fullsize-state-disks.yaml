# A full-size S2 shear state for the solver's benchmarks (scripts/bench/horizon.py,
# scripts/bench/fullsize.py): the compaction of configs/disks.yaml (10000 disks) at the
# screening tolerance 1.666e-4, as for S1 (fullsize-state-pentagons.yaml), then its shear at
# the same tolerance to eq 0.01, one record every 500 steps.
base: ../disks.yaml
set: {solver.tolerance: 1.666e-4, stages.shear.until.eq: 0.01}
replicas: {seeds: [1]}
