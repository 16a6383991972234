# The XT28 stack, one container per node, on one bridge network:
#
#   docker compose -f docker/compose.yaml up --build      # drive the forest route, record to the volume
#   docker compose -f docker/compose.yaml down            # SIGTERM -> SIGINT to each node: files finished
#   docker compose -f docker/compose.yaml run --rm recorder ros2 run xt28_policy xt28-report /recordings/<file>.mcap \
#       --terrain forest_route --route /opt/xt28/routes/forest_route.yaml -o /recordings/<file>.png
#
# Every service shares ROS_DOMAIN_ID and RMW_IMPLEMENTATION; Fast DDS uses the UDPv4-only
# profile of fastdds.xml (containers share no /dev/shm, so shared-memory transport must be off).
# Fast DDS 2.14 (Jazzy) reads FASTRTPS_DEFAULT_PROFILES_FILE; FASTDDS_DEFAULT_PROFILES_FILE is
# the Fast DDS 3 name, set as well.  ROS_AUTOMATIC_DISCOVERY_RANGE must not be LOCALHOST:
# with it rmw_fastrtps replaces the profile's transports.
name: xt28

x-ros: &ros
  image: xt28:jazzy
  build:
    context: ..
    dockerfile: docker/Dockerfile
  environment: &ros-env
    ROS_DOMAIN_ID: "${ROS_DOMAIN_ID:-28}"
    RMW_IMPLEMENTATION: rmw_fastrtps_cpp
    ROS_AUTOMATIC_DISCOVERY_RANGE: SUBNET
    FASTRTPS_DEFAULT_PROFILES_FILE: /opt/xt28/fastdds.xml
    FASTDDS_DEFAULT_PROFILES_FILE: /opt/xt28/fastdds.xml
  volumes:
    - ./fastdds.xml:/opt/xt28/fastdds.xml:ro
  networks: [ros]
  stop_signal: SIGTERM  # the entrypoint turns it into SIGINT for the node's process group
  stop_grace_period: 15s

services:
  sim:
    <<: *ros
    command: [ros2, run, xt28_sim, sim_node, --ros-args,
              -p, mode:=realtime, -p, terrain:=forest_route,
              -p, start_x:=-26.0, -p, start_y:=-24.0, -p, start_heading:=0.7853982]  # the route's start

  policy:
    <<: *ros
    depends_on: [sim]
    command: [ros2, run, xt28_policy, policy_node, --ros-args, -p, "actor:=${XT28_ACTOR:-shipped}"]

  waypoints:
    <<: *ros
    depends_on: [sim]
    command: [ros2, run, xt28_waypoints, waypoint_node, --ros-args,
              -p, route_file:=/opt/xt28/routes/forest_route.yaml]

  recorder:
    <<: *ros
    volumes:
      - ./fastdds.xml:/opt/xt28/fastdds.xml:ro
      - recordings:/recordings
    command: [ros2, run, xt28_msgs_py, recorder_node, --ros-args, -p, directory:=/recordings]

volumes:
  recordings: {}

networks:
  ros:
    driver: bridge
