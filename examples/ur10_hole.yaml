# One hole drilled with a Universal Robots UR10 from example-robot-data (pip install 'stiffopt[robots]').
# The description carries no joint compliances, so this example ASSUMES one value for every joint:
# the results rank configurations relative to each other only (docs/robots.md).
#
#   stiffopt optimise examples/ur10_hole.yaml
#   stiffopt optimise examples/ur10_hole.yaml --json

robot:
  name: ur10                      # registry name (stiffopt robots); or urdf: path/to/ur10.urdf
  tip: tool0                      # the flange link
  base: base_link
  tool: {xyz: [0.0, 0.0, 0.15]}   # drill tip 0.15 m along the flange z axis
  joint_compliance: {assume: 1.0e-4}   # rad/(N m) on every joint: relative ranking only

process:
  tolerance: {type: cylinder, radius: 0.5e-3, length: 5.0e-3}
  wrench: {type: fixed, force: [0.0, 0.0, -50.0]}

metric: tolerance

obstacles:
  - {type: plane, name: floor, xyz: [0.0, 0.0, -0.05]}   # 5 cm below the base frame origin

task:
  name: hole
  xyz: [0.70, 0.20, 0.10]         # m, base_link frame
  axis: [0.0, 0.0, -1.0]
  free_rotation: true

search:
  seed: 0
  starts: 200
  tool_radius: 0.03               # the drill body, checked against the floor and the arm
