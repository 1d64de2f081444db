# The shape study's remaining knobs on S1 (docs/shape-study.md) at 400 grains, each alone against
# configs/small/pentagons.yaml, seeds 1-3 (paired with shape-seeds-pentagons.yaml's first three):
# - the walls' mass: 128 kg and 12800 kg for every wall (the auto mass gives the lateral walls
#   1279 kg here, the top and bottom 617 kg; the top wall is velocity-driven in the shear);
# - a looser start: the generated lattice at a solid fraction of 0.15 instead of the densest the generator places (0.272);
# - a faster compaction: the homothetic phase at 2.0 1/s instead of 0.676 1/s;
# - a stricter end of compaction: kinetic energy 1e-7, stress error 0.005, 40 checks;
# - the polygon contact construction's alert distance: 3.75e-4 m and 3.75e-3 m around the
#   engine's 1.25e-3 m (0.1 x the smallest radius), and when two faces touch edge to edge:
#   solver.parallel_tolerance 1e-4 and 3e-2 rad around 1e-3.
base: ../small/pentagons.yaml
set: {solver.tolerance: 1.666e-4}  # the tolerance this study was measured at (docs/shape-study.md)
settings:
  - {sample.wall_mass: 128.0}
  - {sample.wall_mass: 12800.0}
  - {sample.packing_fraction: 0.15}
  - {stages.compaction.strain_rate: 2.0}
  - {stages.compaction.until.kinetic_energy: 1.0e-7, stages.compaction.until.stress_error: 0.005, stages.compaction.until.checks: 40}
  - {solver.alert: 3.75e-4}
  - {solver.alert: 3.75e-3}
  - {solver.parallel_tolerance: 1.0e-4}
  - {solver.parallel_tolerance: 3.0e-2}
replicas: {seeds: [1, 2, 3]}
