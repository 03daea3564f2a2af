# The thesis' drilling cell (sections 6.1-6.4, appendix E, figure E.1) as a stiffopt study.
#
#   stiffopt study examples/drilling.yaml --out results/
#
# Kuka LBR iiwa 14 R820 (bundled model, joint compliances of thesis table 5.1) on a table whose top
# is the plane z = 0 of the robot base frame; a hand drill with its tip 0.20 m along the flange z
# axis. A vice holds a 50 x 20 x 5 mm aluminium blank with 5 holes (spaced along its 50 mm side);
# the vice is bolted on a grid of table positions in front of (+x) and beside (+y) the robot,
# 0.35-1.1 m from the base, in three orientations (figure 6.3): horizontal (drilling down) and two
# vertical ones (drilling horizontally, away from the robot along +x, or along +y).
#
# Vice frame: origin at the centre of the blank's drilled face, z = the face's outward normal (the
# drill moves along -z), x = the blank's 50 mm side. Orientation `xyz` is the vice frame's offset
# from the table position (m), `rpy` its rotation (URDF roll-pitch-yaw, rad).
name: drilling
seed: 0

robot:
  name: iiwa14
  tool: {xyz: [0.0, 0.0, 0.20], rpy: [0.0, 0.0, 0.0]}      # drill tip along flange z

process:                                                     # section 6.4, at the drill tip (TCP)
  tolerance: {type: cylinder, radius: 0.5e-3, length: 5.0e-3}  # eps = 0.5 mm, l = 5 mm (C.17)
  wrench:                                                    # 50 +- 5 N axial (rank-1 covariance)
    type: gaussian
    mean: [0, 0, -50, 0, 0, 0]                               # the blank pushes the drill back (-tool z)
    std: [0, 0, 5, 0, 0, 0]

metrics:                                                     # the first one is the primary metric
  - tolerance
  - expected_tolerance
  - axial_compliance
  - translational_isometry
compare: optimise        # every metric optimised on its own (its own best and worst configuration)
aggregate: worst         # a placement is as good as its worst hole

task:
  free_rotation: true                                        # rotation about the drill axis is free
  stroke: {depth: 0.005, exit: 0.001, step: 0.001}           # feed 5 mm through the blank + 1 mm;
                                                             # a configuration's value = worst waypoint
obstacles:
  - {type: box, name: table, size: [1.6, 1.6, 0.05], xyz: [0.4, 0.3, -0.026]}

search:                                                     # per target; seeds from the study seed
  starts: 64
  refine: 4
  tool_radius: 0.03                                          # the drill body, checked against obstacles
  # the margins every optimum keeps (constraints; the study defaults, docs/study.md "Margins"):
  limit_margin: 0.08726646259971647                          # 5 deg from every joint limit (rad)
  singularity_margin: 0.02                                   # task-Jacobian smallest singular value
  clearance: 0.005                                           # 5 mm from the table, the vice, the robot

neighbour_seeding: {enabled: true, radius: 0.2, max_neighbours: 4}   # reach's optimisation step

# The recommendation (docs/study.md, "The recommended placement"); these three change no target's
# result: editing them resumes. How far the bolted vice may really sit off (+- per base axis):
placement_tolerance: {xyz: 0.005, rpy_deg: 1.0}
robust: {samples: 16, candidates: 8}      # the 8 best placements, 16 misplacements each, holes re-optimised
refine_placement:                         # the vice pose optimised between the bolt holes (x, y, yaw);
  enabled: false                          # true: +~0.6x the main job's CPU time (docs/study.md), resumes
  cells: 1                                # the recommended cell (2: also the runner-up)
  max_evaluations: 16
  method: Nelder-Mead

table: {xy_min: [-0.4, -0.5], xy_max: [1.2, 1.1]}            # outline drawn in the heat maps

targets:
  - type: workpiece
    name: blank 50x20x5
    holes: {count: 5, spacing: 0.008, axis: x}               # 5 holes, 8 mm apart on the 50 mm side
    positions:
      x: {start: -0.25, stop: 1.0, step: 0.125}              # the table's grid of bolt holes
      y: {start: -0.25, stop: 1.0, step: 0.125}
      z: 0.0
      min_distance: 0.35
      max_distance: 1.1
    orientations:
      - {name: horizontal (drill down), rpy: [0, 0, 0], xyz: [0, 0, 0.105]}
      - {name: vertical (drill +x), rpy: [1.5707963267948966, 0, -1.5707963267948966], xyz: [0, 0, 0.15]}
      - {name: vertical (drill +y), rpy: [1.5707963267948966, 0, 0], xyz: [0, 0, 0.15]}
    obstacles:                                               # in the vice frame, moved with it
      - {type: box, name: vice, size: [0.16, 0.10, 0.09], xyz: [0, 0, -0.052]}
