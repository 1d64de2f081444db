# The S2 state of the solver's accuracy at 2000 grains (scripts/bench/horizon.py; BENCHMARKS.md,
# "A short stretch of the shear"): configs/small/disks.yaml at 2000 disks, its solver (NLGS,
# quad 5e-5, cap 2000), compacted, then sheared to eq 0.1 with a record every 500 steps.
name: S2-disks-2000-horizon
seed: 1
density: 2600.0
friction: {grain_grain: 0.4, grain_wall: 0.0}
sample:
  shape: disk
  count: 2000
  size_classes:
    - {diameter: 0.025, fraction: 0.50}
    - {diameter: 0.0375, fraction: 0.34}
    - {diameter: 0.05, fraction: 0.16}
  aspect_ratio: 2.0
  wall_mass: auto
# Solver: dt 1e-3 and NLGS tolerance 5e-5, the cheapest settings within the accuracy rule for
# both shapes (BENCHMARKS.md, "Run time against error by ensembles"; 1.666e-4 lowers S1's
# residual q/p by 0.020 and its fabric anisotropy by 0.028); at the 2000-sweep cap 14-21 %
# (S1) and 25-26 % (S2) of the shear's steps stop unconverged (BENCHMARKS.md, "Small
# variants"), and the run says so.
solver: {dt: 1.0e-3, tolerance: 5.0e-5, max_iterations: 2000, theta: 0.5, gap_recovery_time: 0.05, gap_recovery_slop: 1.0e-4}
stages:
  - name: compaction
    kind: isotropic
    confining_stress: 1.0e4
    max_duration: 5.0
    strain_rate: 0.676
    stress_control_from: 0.1
    until: {kinetic_energy: 1.0e-6, stress_error: 0.01, checks: 10, check_every: 50}
  - name: shear
    kind: biaxial
    confining_stress: 1.0e4
    velocity: 0.01
    until: {eq: 0.1}
output: {every: 500}
