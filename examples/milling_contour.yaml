# A half-circle contour (radius 80 mm, 41 waypoints ~6 mm apart) milled with the bundled iiwa14 as
# ONE continuous motion (thesis 7.7). The cutting force is given in the path frame (x = feed
# direction, y = contour normal, z = tool axis), so it turns with the path; the tolerance too.
#
#   stiffopt path examples/milling_contour.yaml --out runs/mc && stiffopt view runs/mc

robot:
  name: iiwa14
  tool: {xyz: [0.0, 0.0, 0.15]}          # mill tip 0.15 m along the flange z

process:                                 # path frame: [feed, normal, axial]
  tolerance: {type: ellipsoid, semi_axes: [1.0, 0.5e-3, 1.0e-3]}   # 0.5 mm across the wall, 1 mm in depth, free along the feed
  wrench: {type: gaussian, mean: [-6, 9, -3, 0, 0, 0], std: [1.2, 1.8, 0.6, 0, 0, 0]}   # N: feed, normal, axial

metric: tolerance                        # or expected_tolerance / probability_within (Gaussian wrench)

obstacles:
  - {type: plane, name: floor}

search: {seed: 0, starts: 32}

path:
  kind: milling
  free_rotation: true                    # the spindle turns: the rotation about the tool axis is free
  max_joint_step: 0.05                   # rad, every joint, between consecutive waypoints
  deviation: 2.0e-4                      # m: the joint interpolation stays this close to the contour
  feed_rate: 0.02                        # m/s
  waypoints:                             # m, base frame; or {csv: contour.csv} with x,y,z,ax,ay,az
    - {xyz: [0.55000, -0.08000, 0.20], axis: [0, 0, -1]}
    - {xyz: [0.55628, -0.07975, 0.20], axis: [0, 0, -1]}
    - {xyz: [0.56251, -0.07902, 0.20], axis: [0, 0, -1]}
    - {xyz: [0.56868, -0.07779, 0.20], axis: [0, 0, -1]}
    - {xyz: [0.57472, -0.07608, 0.20], axis: [0, 0, -1]}
    - {xyz: [0.58061, -0.07391, 0.20], axis: [0, 0, -1]}
    - {xyz: [0.58632, -0.07128, 0.20], axis: [0, 0, -1]}
    - {xyz: [0.59180, -0.06821, 0.20], axis: [0, 0, -1]}
    - {xyz: [0.59702, -0.06472, 0.20], axis: [0, 0, -1]}
    - {xyz: [0.60196, -0.06083, 0.20], axis: [0, 0, -1]}
    - {xyz: [0.60657, -0.05657, 0.20], axis: [0, 0, -1]}
    - {xyz: [0.61083, -0.05196, 0.20], axis: [0, 0, -1]}
    - {xyz: [0.61472, -0.04702, 0.20], axis: [0, 0, -1]}
    - {xyz: [0.61821, -0.04180, 0.20], axis: [0, 0, -1]}
    - {xyz: [0.62128, -0.03632, 0.20], axis: [0, 0, -1]}
    - {xyz: [0.62391, -0.03061, 0.20], axis: [0, 0, -1]}
    - {xyz: [0.62608, -0.02472, 0.20], axis: [0, 0, -1]}
    - {xyz: [0.62779, -0.01868, 0.20], axis: [0, 0, -1]}
    - {xyz: [0.62902, -0.01251, 0.20], axis: [0, 0, -1]}
    - {xyz: [0.62975, -0.00628, 0.20], axis: [0, 0, -1]}
    - {xyz: [0.63000, 0.00000, 0.20], axis: [0, 0, -1]}
    - {xyz: [0.62975, 0.00628, 0.20], axis: [0, 0, -1]}
    - {xyz: [0.62902, 0.01251, 0.20], axis: [0, 0, -1]}
    - {xyz: [0.62779, 0.01868, 0.20], axis: [0, 0, -1]}
    - {xyz: [0.62608, 0.02472, 0.20], axis: [0, 0, -1]}
    - {xyz: [0.62391, 0.03061, 0.20], axis: [0, 0, -1]}
    - {xyz: [0.62128, 0.03632, 0.20], axis: [0, 0, -1]}
    - {xyz: [0.61821, 0.04180, 0.20], axis: [0, 0, -1]}
    - {xyz: [0.61472, 0.04702, 0.20], axis: [0, 0, -1]}
    - {xyz: [0.61083, 0.05196, 0.20], axis: [0, 0, -1]}
    - {xyz: [0.60657, 0.05657, 0.20], axis: [0, 0, -1]}
    - {xyz: [0.60196, 0.06083, 0.20], axis: [0, 0, -1]}
    - {xyz: [0.59702, 0.06472, 0.20], axis: [0, 0, -1]}
    - {xyz: [0.59180, 0.06821, 0.20], axis: [0, 0, -1]}
    - {xyz: [0.58632, 0.07128, 0.20], axis: [0, 0, -1]}
    - {xyz: [0.58061, 0.07391, 0.20], axis: [0, 0, -1]}
    - {xyz: [0.57472, 0.07608, 0.20], axis: [0, 0, -1]}
    - {xyz: [0.56868, 0.07779, 0.20], axis: [0, 0, -1]}
    - {xyz: [0.56251, 0.07902, 0.20], axis: [0, 0, -1]}
    - {xyz: [0.55628, 0.07975, 0.20], axis: [0, 0, -1]}
    - {xyz: [0.55000, 0.08000, 0.20], axis: [0, 0, -1]}

objective: max
