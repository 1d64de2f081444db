# The demo: 200 disks, isotropic compaction then a short biaxial compression (eq = 0.05).
# Runs in about a minute; `make demo` runs it, analyses it and draws the figures.
name: demo-disks
seed: 0
density: 2600.0
friction: {grain_grain: 0.4, grain_wall: 0.0}
sample:
  shape: disk
  count: 200
  size_classes:
    - {diameter: 0.025, fraction: 0.50}
    - {diameter: 0.0375, fraction: 0.34}
    - {diameter: 0.05, fraction: 0.16}
  aspect_ratio: 2.0
solver: {dt: 1.0e-3, tolerance: 1.666e-4, max_iterations: 2000}
stages:
  - name: compaction
    kind: isotropic
    confining_stress: 1.0e4
    max_duration: 3.0
    until: {kinetic_energy: 1.0e-6, stress_error: 0.01, checks: 5, check_every: 50}
  - name: shear
    kind: biaxial
    confining_stress: 1.0e4
    velocity: 0.01
    until: {eq: 0.05}
output: {every: 50}
