# A Ray cluster on the project's image: a head, N workers, and the experiment suite run on it.
#
#   docker compose -f docker/compose.ray.yaml up --build --scale ray-worker=3 experiments
#   docker compose -f docker/compose.ray.yaml down
#
# On several machines: start the head on one (its port 6379 published; every machine on one
# network, as Ray requires) and on each other machine
#   docker run --rm --network host -e RAY_worker_niceness=0 xt28:jazzy ray start --address HEAD:6379 --block
# then run any --ray command against it, e.g.
#   xt28-experiments all --ray HEAD:6379          (or xt28-evaluate POLICY --lessons 1 4 --ray HEAD:6379)
#   xt28-train --run-dir training/big --n-envs 64 --ray HEAD:6379   (the learner here)
#     (the learner connects to each env actor's ephemeral port on its node; behind a firewall that passes only
#      Ray's ports add --ray-transport calls)
# The workers import the xt28 packages from the image, so every node runs the same image.  --shm-size:
# Ray's object store lives in /dev/shm.  The results land in the experiments service's volume.
name: xt28-ray

x-ray: &ray
  image: xt28:jazzy
  build:
    context: ..
    dockerfile: docker/Dockerfile
  environment:
    RAY_USAGE_STATS_ENABLED: "0"
    RAY_worker_niceness: "0"  # (Ray's default 15 leaves the episodes behind every other process on a node)
  shm_size: 2gb
  networks: [ray]

services:
  ray-head:
    <<: *ray
    command: [ray, start, --head, --port=6379, "--num-cpus=${XT28_HEAD_CPUS:-1}", --include-dashboard=false,
              --block]

  ray-worker:
    <<: *ray
    depends_on: [ray-head]
    command: [ray, start, --address=ray-head:6379, --block]

  experiments:
    <<: *ray
    depends_on: [ray-head, ray-worker]
    volumes:
      - results:/results
    command: [xt28-experiments, all, --ray, "ray-head:6379", --out, /results]

volumes:
  results: {}

networks:
  ray:
    driver: bridge
