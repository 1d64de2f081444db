# The compaction of configs/small/disks.yaml alone (no shear stage), at the NLGS tolerance the shape
# study was measured at (1.666e-4; docs/shape-study.md): the shape study's compacted-state ensembles
# (configs/sweeps/shape-compaction-*disks.yaml). A member's packing is that of the same seed's
# member of shape-seeds-disks.yaml at its compaction's end.
# The rest is configs/small/disks.yaml's (its comments say why), less its shear stage.
name: S2-disks-small-compaction
seed: 1
density: 2600.0
friction: {grain_grain: 0.4, grain_wall: 0.0}
sample:
  shape: disk
  count: 400
  size_classes:
    - {diameter: 0.025, fraction: 0.50}
    - {diameter: 0.0375, fraction: 0.34}
    - {diameter: 0.05, fraction: 0.16}
  aspect_ratio: 2.0
  wall_mass: auto
solver: {dt: 1.0e-3, tolerance: 1.666e-4, max_iterations: 2000, theta: 0.5, gap_recovery_time: 0.05, gap_recovery_slop: 1.0e-4}
stages:
  - name: compaction
    kind: isotropic
    confining_stress: 1.0e4
    max_duration: 5.0
    strain_rate: 0.676
    stress_control_from: 0.1
    until: {kinetic_energy: 1.0e-6, stress_error: 0.01, checks: 10, check_every: 50}
output: {every: 100}
