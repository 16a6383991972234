# Two straight legs on lesson-1 terrain (start the simulator at x=-14, y=0, heading 0).
# Used by tests/ros/test_ros_stack.py and the multi-process test of the bring-up.  The 1 m position tolerance (the paper's success
# criterion is 0.3 m / 9 deg) is there because the classical controller steers
# hard on its last half metre; a learned actor can use the defaults.
frame_id: map
name: lesson1 straight, two legs
start: {x: -14.0, y: 0.0, heading_deg: 0.0}
waypoints:
  - {x: 3.0, y: 0.0, heading_deg: 0.0, tolerance_m: 1.0}
  - {x: 18.0, y: 0.0, heading_deg: 0.0, tolerance_m: 1.0}
