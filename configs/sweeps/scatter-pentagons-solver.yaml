# The scatter benchmark, S1, at the configs' NLGS tolerance 5e-5: the solver's sweep order,
# relaxation and method, one at a time; the same start, twins and shear as
# scatter-pentagons-configs.yaml, whose T = 0.05 s setting is the baseline they compare with
# (scripts/study/scatter.py runs/sweeps/scatter-pentagons-configs+...-configs-more+...-solver).
base: bases/pentagons-shear-from.yaml
set:
  initial.run: ../../../runs/scatter/compacted-pentagons.h5
  initial.record: compaction
  stages.shear.until.eq: 0.3
  solver.tolerance: 5.0e-5
settings:
  - {solver.relaxation: 1.3}                                  # NLGS relaxation
  - {solver.threads: 2}                                       # another sweep order (two parts)
  - {solver.method: nncg}                                     # nonsmooth nonlinear CG on NLGS
replicas: {seeds: [1, 2, 3, 4, 5, 6, 7, 8], perturb: 1.0e-6}
