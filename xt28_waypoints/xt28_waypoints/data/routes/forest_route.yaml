# The forest route: nine waypoints out and back on the shipped scanned terrain
# "forest_route" (80 m x 80 m of the bcts_4 airborne laser scan, centred on the
# origin, mean slope 12 deg).  The paper's route (Laxsjon) is not published; this
# one is ours: it starts at the south-west corner, loops through the gentler
# western half (the steep ravine in the north-east is left out) and comes back,
# legs of 10-16 m, turns of at most 70 deg.  Tolerances: the paper's 0.3 m / 9 deg.
frame_id: map
name: forest route
start: {x: -30.0, y: -30.0, heading_deg: 45.0}
waypoints:
  - {x: -20.0, y: -20.0, heading_deg: 45.0}
  - {x: -8.0, y: -14.0, heading_deg: 0.0}
  - {x: 5.0, y: -14.0, heading_deg: 0.0}
  - {x: 14.0, y: -6.0, heading_deg: 60.0}
  - {x: 10.0, y: 6.0, heading_deg: 120.0}
  - {x: -2.0, y: 12.0, heading_deg: 180.0}
  - {x: -16.0, y: 8.0, heading_deg: 210.0}
  - {x: -24.0, y: -4.0, heading_deg: 250.0}
  - {x: -28.0, y: -18.0, heading_deg: 270.0}
