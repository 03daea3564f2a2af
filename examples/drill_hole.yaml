# One hole drilled with the bundled iiwa14 (thesis section 6): find the joint configuration that
# minimises the tolerance metric m (eq. 3.11) over the rotation about the drill axis and the arm's
# self-motion, and show how much worse the other configurations are.
#
#   stiffopt optimise examples/drill_hole.yaml          # table
#   stiffopt optimise examples/drill_hole.yaml --json   # {"best": {"q": [...], "metric": m}, ...}

robot:
  name: iiwa14
  tool: {xyz: [0.0, 0.0, 0.20], rpy: [0.0, 0.0, 0.0]}   # drill tip 0.20 m along flange z, no rotation
  # payload: {mass: 2.5, com: [0.0, 0.0, -0.08]}   # the spindle's weight: kg, centre of mass in the TCP frame (m)
  # mount: floor                                      # floor | ceiling | wall | {rpy: [r, p, y]}: sets gravity

process:
  # cylindrical tolerance at the tip: eps = 0.5 mm, l = 5 mm (thesis eq. C.17)
  tolerance: {type: cylinder, radius: 0.5e-3, length: 5.0e-3}
  # 50 N along the tool (drill) axis at the tip (the workpiece pushing back against the feed)
  wrench: {type: fixed, force: [0.0, 0.0, -50.0], moment: [0.0, 0.0, 0.0]}

metric: tolerance            # m = sqrt(dX^T T dX), dX = C_x F at the tip (TCP axes)

obstacles:
  # the floor z = 0 under the robot base: the half-space z < 0. The base link stands on it; links
  # fixed to the base are never checked against obstacles, so base/floor contact is excluded.
  - {type: plane, name: floor, xyz: [0.0, 0.0, 0.0], normal: [0.0, 0.0, 1.0]}

task:
  name: hole
  xyz: [0.55, 0.10, 0.25]    # hole entry point, m, robot base frame
  axis: [0.0, 0.0, -1.0]     # drill axis (tool z) pointing down: tool z = -z of the base
  free_rotation: true        # the rotation about the drill axis is free

search:
  seed: 0
  starts: 160

# compensate: {gravity: true, process: true}   # also print q_command: the joints to command so that the
#                                              # links land on q under gravity and the wrench (docs/user_guide.md)
