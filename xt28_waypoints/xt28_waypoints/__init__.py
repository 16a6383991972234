"""Routes for the Xt28 and the waypoint node that sequences their targets."""
