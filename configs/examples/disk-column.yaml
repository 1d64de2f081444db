# A column of 10 disks (diameter 2.5 cm) stacked on a fixed floor, settling
# under gravity for 0.5 s: the contract's example scene with disks only.
name: disk-column
seed: 1
gravity: [0.0, -9.81]             # m/s^2
density: 2600.0                   # kg/m^3
friction: {grain_grain: 0.4, grain_wall: 0.0}
walls:                            # grains stay on the side the normal points to
  - {name: floor, point: [0.0, 0.0], normal: [0.0, 1.0]}
bodies:                           # touching: centres one diameter apart
  - {shape: disk, diameter: 0.025, position: [0.0, 0.0125]}
  - {shape: disk, diameter: 0.025, position: [0.0, 0.0375]}
  - {shape: disk, diameter: 0.025, position: [0.0, 0.0625]}
  - {shape: disk, diameter: 0.025, position: [0.0, 0.0875]}
  - {shape: disk, diameter: 0.025, position: [0.0, 0.1125]}
  - {shape: disk, diameter: 0.025, position: [0.0, 0.1375]}
  - {shape: disk, diameter: 0.025, position: [0.0, 0.1625]}
  - {shape: disk, diameter: 0.025, position: [0.0, 0.1875]}
  - {shape: disk, diameter: 0.025, position: [0.0, 0.2125]}
  - {shape: disk, diameter: 0.025, position: [0.0, 0.2375]}
solver: {dt: 1.0e-3, tolerance: 1.666e-4, max_iterations: 10000, theta: 0.5}
stages:
  - {name: settle, kind: free, duration: 0.5}   # seconds of simulated time
output: {every: 10}               # record every 10th step and the last step of each stage
