# The forest route: nine waypoints out and back on the shipped scanned terrain
# "forest_route" (80 m x 80 m of the bcts_4 airborne laser scan, centred on the
# origin, mean slope 12 deg).  The paper's route (Laxsjon) is not published; this
# one is ours: from the south-west corner out along the slope's diagonal band,
# a turn below the steep north-eastern ravine, and back; legs of 11-14 m.
# Tolerances: the paper's 0.3 m / 9 deg.  Used by xt28-bringup (the demo) and by
# the forest-route experiment (xt28-experiments run route).
frame_id: map
name: forest route
start: {x: -26.0, y: -24.0, heading_deg: 45.0}
waypoints:
  - {x: -17.0, y: -15.0, heading_deg: 45.0}
  - {x: -7.0, y: -6.0, heading_deg: 42.0}
  - {x: 4.0, y: 2.0, heading_deg: 45.0}
  - {x: 12.0, y: 12.0, heading_deg: 60.0}
  - {x: 13.0, y: 24.0, heading_deg: 120.0}
  - {x: 2.0, y: 22.0, heading_deg: 200.0}
  - {x: -6.0, y: 11.0, heading_deg: 230.0}
  - {x: -15.0, y: 0.0, heading_deg: 225.0}
  - {x: -24.0, y: -12.0, heading_deg: 225.0}
