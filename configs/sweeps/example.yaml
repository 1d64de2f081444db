# The README's sweep example: the small disks at two grain-grain frictions, three replicas
# each (seeds 1, 2, 3 of the base). cdsim sweep configs/sweeps/example.yaml --analyze
base: ../small/disks.yaml
grid:
  friction.grain_grain: [0.2, 0.4]
replicas: 3          # seeds seed, seed+1, seed+2 of the base
