# syntax=docker/dockerfile:1
# The XT28 stack on ROS 2 Jazzy: the four packages built with colcon into /opt/xt28/ros2_ws.
#
#   docker compose -f docker/compose.yaml build        (context: the repository root)
#   docker run --rm -it xt28:jazzy ros2 run xt28_msgs_py recorder_node --help
#
# rclpy, the message packages, Fast DDS and the ros2 CLI come from the image's system ROS;
# the Python dependencies (torch CPU build, pybullet, mcap, ...) live in a virtual environment
# created with --system-site-packages on top of it, pinned by requirements.txt/constraints.txt
# (the ros-jazzy-* PyPI wheels of those files are left out: the system ROS provides them).
# colcon runs from that venv, so the installed executables' shebang is the venv's python.
FROM ros:jazzy

SHELL ["/bin/bash", "-o", "pipefail", "-c"]
ENV DEBIAN_FRONTEND=noninteractive \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PIP_NO_CACHE_DIR=1 \
    PYTHONUNBUFFERED=1

# ROS parts beyond ros-core, and the system libraries of the Python wheels
# (open3d: libusb-1.0-0, libgl1, libgomp1), and a C compiler for the simulator's sub-step plugin.
RUN apt-get update && apt-get install -y --no-install-recommends \
        python3-venv python3-pip \
        ros-jazzy-rmw-fastrtps-cpp \
        ros-jazzy-common-interfaces ros-jazzy-diagnostic-msgs ros-jazzy-std-srvs \
        ros-jazzy-ros2bag ros-jazzy-rosbag2-storage-mcap \
        libusb-1.0-0 libgl1 libgomp1 \
        gcc libc6-dev \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /opt/xt28
ENV VIRTUAL_ENV=/opt/xt28/venv
RUN python3 -m venv --system-site-packages "$VIRTUAL_ENV" && touch "$VIRTUAL_ENV/COLCON_IGNORE"
ENV PATH="$VIRTUAL_ENV/bin:$PATH"

COPY requirements.txt constraints.txt ./
RUN grep -v -E '^(ros-jazzy-|torch)' requirements.txt > requirements.image.txt \
    && pip install "setuptools==79.0.1" wheel \
    && pip install --index-url https://download.pytorch.org/whl/cpu "torch==2.13.0" \
    && pip install -r requirements.image.txt -c constraints.txt

# The workspace: the packages copied into ros2_ws/src (the repository's ros2_ws/src holds symlinks).
COPY xt28_msgs_py ros2_ws/src/xt28_msgs_py
COPY xt28_sim ros2_ws/src/xt28_sim
COPY xt28_policy ros2_ws/src/xt28_policy
COPY xt28_waypoints ros2_ws/src/xt28_waypoints
COPY ros2_ws/README.md ros2_ws/README.md
RUN source /opt/ros/jazzy/setup.bash \
    && cd ros2_ws \
    && python -m colcon build --event-handlers console_cohesion+ \
    && rm -rf build log \
    && python -m colcon list --base-paths src | grep -c '(ros.ament_python)' | grep -qx 4

# The vehicle's sub-step loop in compiled code (xt28_sim.native), built once into the image for every user.
ENV XT28_CACHE_DIR=/opt/xt28/native
RUN source /opt/ros/jazzy/setup.bash && source ros2_ws/install/setup.bash && python -m xt28_sim.native && chmod -R a+rX /opt/xt28/native

# glibc's malloc on huge pages in every process of the image (read when a process starts; a height field builds in
# half the time: xt28_sim.malloc.MALLOC_HUGE_PAGES; a no-op where the host's transparent huge pages are "never").
ENV GLIBC_TUNABLES=glibc.malloc.hugetlb=1

# Routes for the waypoint node, the Fast DDS profile, the entrypoint.
COPY xt28_waypoints/xt28_waypoints/data/routes /opt/xt28/routes
COPY docker/fastdds.xml /opt/xt28/fastdds.xml
COPY docker/entrypoint.sh /opt/xt28/entrypoint.sh

ENV ROS_DISTRO=jazzy \
    RMW_IMPLEMENTATION=rmw_fastrtps_cpp \
    FASTRTPS_DEFAULT_PROFILES_FILE=/opt/xt28/fastdds.xml \
    FASTDDS_DEFAULT_PROFILES_FILE=/opt/xt28/fastdds.xml \
    XT28_WS=/opt/xt28/ros2_ws
VOLUME ["/recordings"]
ENTRYPOINT ["/opt/xt28/entrypoint.sh"]
CMD ["bash"]
