# A row of 8 holes (15 mm pitch) drilled with the bundled iiwa14 as ONE program (thesis 7.7):
# every hole gets the configuration that keeps the worst hole's tolerance metric (eq. 3.11) lowest
# while consecutive holes stay within max_joint_step of each other (the tool retracts between
# holes; a larger move would be a reconfiguration, counted and placed where it costs least).
#
#   stiffopt path examples/drill_pattern.yaml                # table
#   stiffopt path examples/drill_pattern.yaml --json         # {"q": [...], "objective": ..., ...}
#   stiffopt path examples/drill_pattern.yaml --out runs/dp  # trajectory.csv, joint_trajectory.yaml, figures
#   stiffopt view runs/dp                                    # play the path back

robot:
  name: iiwa14
  tool: {xyz: [0.0, 0.0, 0.20]}          # drill tip 0.20 m along the flange z

process:                                 # TCP frame (drilling)
  tolerance: {type: cylinder, radius: 0.5e-3, length: 5.0e-3}
  wrench: {type: gaussian, mean: [0, 0, -50, 0, 0, 0], std: [0, 0, 5, 0, 0, 0]}   # 50 +- 5 N axial

metric: tolerance                        # with a Gaussian wrench: at its mean; try expected_tolerance

obstacles:
  - {type: plane, name: floor}

search: {seed: 0, starts: 48}            # the global search at every hole

path:
  kind: drilling
  free_rotation: true                    # rotation about the drill axis free at every hole
  max_joint_step: 0.2                    # rad, every joint, from one hole to the next
  stroke: {depth: 5.0e-3, step: 2.5e-3}  # each hole's feed, followed from its start configuration
  retract: 0.01                          # m above each hole the tool retracts to; the approach/retract
                                         # lines and the joint-space transfer between holes are collision checked
  feed_rate: 0.05                        # m/s TCP speed (trajectory timing: the stroke, the transfers
                                         # are limited by the URDF joint velocities too)
  # reconfiguration_cost: 0.05           # price of one reconfiguration in metric units (default:
  #                                      # the fewest reconfigurations first)
  waypoints:                             # hole entry points, m, base frame; drill axis down
    - {xyz: [0.500, 0.10, 0.25], axis: [0, 0, -1]}
    - {xyz: [0.515, 0.10, 0.25], axis: [0, 0, -1]}
    - {xyz: [0.530, 0.10, 0.25], axis: [0, 0, -1]}
    - {xyz: [0.545, 0.10, 0.25], axis: [0, 0, -1]}
    - {xyz: [0.560, 0.10, 0.25], axis: [0, 0, -1]}
    - {xyz: [0.575, 0.10, 0.25], axis: [0, 0, -1]}
    - {xyz: [0.590, 0.10, 0.25], axis: [0, 0, -1]}
    - {xyz: [0.605, 0.10, 0.25], axis: [0, 0, -1]}

objective: max                           # the worst hole; or mean
