# S1 small variant (400 grains): regular pentagons, the study's polydispersity, isotropic compaction under sigma0
# then biaxial compression (top wall at 1 cm/s, lateral walls at sigma0) to eq = 0.4.
# sigma0 = 1e4 Pa (N/m, unit thickness), density 2600 kg/m^3: with rigid grains only the
# inertia number matters, I = (de/dt) <d> sqrt(rho/p) ~ 4e-5 here (quasi-static).
# gap_recovery_time 0.05 s: the penetrations left by each solve are projected out, as in
# the study's configs (cdsim.engine.projection), beyond a slop of 1e-4 m.
# Compaction: in phase 0 the right and top walls close in homothetically, the top one from
# 1 m/s (strain_rate = 1 m/s over the box height, twice the auto rate, whose faster wall moves
# 2 % of d_min a step); stress control (walls at sigma0) from 0.1 sigma0 on both moving walls
# once half the grains carry load on two contacts. With the default switch (0.9 sigma0, auto
# rate) S1 had not met its equilibrium test in 20 s (BENCHMARKS.md, "Isotropic compaction").
name: S1-pentagons-small
seed: 1
density: 2600.0
friction: {grain_grain: 0.4, grain_wall: 0.0}
sample:
  shape: polygon
  sides: 5
  count: 400
  size_classes:
    - {diameter: 0.025, fraction: 0.50}
    - {diameter: 0.0375, fraction: 0.34}
    - {diameter: 0.05, fraction: 0.16}
  aspect_ratio: 2.0
  wall_mass: auto
# Solver: dt 1e-3 and NLGS tolerance 5e-5, the cheapest settings within the accuracy rule for
# pentagons (BENCHMARKS.md, "Run time against error by ensembles"; 1.666e-4 lowers S1's
# residual q/p by 0.020 and its fabric anisotropy by 0.028; the disks' configs take 1.666e-4,
# which moves S2 by less than the rule's bounds); at the 2000-sweep cap 14-21 % of the shear's
# steps stop unconverged (BENCHMARKS.md, "Small variants"), and the run says so. At 2000
# grains it stays within the rule's bounds of NNCG to 2e-5 at 0.30 of its CPU (BENCHMARKS.md,
# "The front at 2000 grains").
solver: {dt: 1.0e-3, tolerance: 5.0e-5, max_iterations: 2000, theta: 0.5, gap_recovery_time: 0.05, gap_recovery_slop: 1.0e-4}
stages:
  - name: compaction
    kind: isotropic
    confining_stress: 1.0e4
    max_duration: 10.0
    strain_rate: 0.676
    stress_control_from: 0.1
    until: {kinetic_energy: 1.0e-6, stress_error: 0.01, checks: 10, check_every: 50}
  - name: shear
    kind: biaxial
    confining_stress: 1.0e4
    velocity: 0.01
    until: {eq: 0.4}
output: {every: 100}
