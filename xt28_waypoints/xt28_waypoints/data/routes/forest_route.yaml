# An example route of nine waypoints on the shipped scanned terrain "forest_route"
# (80 m x 80 m, centred on the origin; start the simulator at the first leg's start,
# e.g. x=-25, y=-25, heading 0.785).  Tolerances: the paper's 0.3 m / 9 deg.
# The poses are ours (the paper's route is not published): legs of about 10-15 m.
frame_id: map
name: forest route (example)
waypoints:
  - {x: -15.0, y: -15.0, heading_deg: 45.0}
  - {x: -5.0, y: -8.0, heading_deg: 20.0}
  - {x: 8.0, y: -6.0, heading_deg: 0.0}
  - {x: 20.0, y: -2.0, heading_deg: 45.0}
  - {x: 24.0, y: 10.0, heading_deg: 90.0}
  - {x: 18.0, y: 20.0, heading_deg: 150.0}
  - {x: 5.0, y: 22.0, heading_deg: 180.0}
  - {x: -8.0, y: 16.0, heading_deg: 210.0}
  - {x: -18.0, y: 6.0, heading_deg: 240.0}
