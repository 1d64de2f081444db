# A full-size S1 shear state for the solver's benchmarks (scripts/bench/fullsize.py,
# scripts/bench/methods.py, scripts/lab/export_problem.py + scripts/lab/profiles.py): the
# compaction of configs/pentagons.yaml (14400 pentagons) at the screening tolerance 1.666e-4
# (at the configs' 5e-5 it needs about 800 sweeps a step and hours), then its shear at the same
# tolerance to eq 0.01, one record every 500 steps.
base: ../pentagons.yaml
set: {solver.tolerance: 1.666e-4, stages.shear.until.eq: 0.01}
replicas: {seeds: [1]}
