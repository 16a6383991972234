"""docker/compose.ray.yaml: a Ray head, workers that join it, and the suite run on it, on the project's image
(checked without a container engine: the services' commands are what Ray and our CLIs accept)."""

from __future__ import annotations

from pathlib import Path

import yaml

from xt28_policy.experiments.cli import _parser
from xt28_policy.parallel import RAY_NICENESS_ENV, RAY_WORKER_NICENESS

COMPOSE = Path(__file__).resolve().parents[2] / "docker" / "compose.ray.yaml"


def test_the_ray_services_form_a_cluster_on_the_project_image():
    services = yaml.safe_load(COMPOSE.read_text())["services"]
    main = yaml.safe_load((COMPOSE.parent / "compose.yaml").read_text())["x-ros"]["image"]
    assert set(services) == {"ray-head", "ray-worker", "experiments"}
    assert {s["image"] for s in services.values()} == {main}  # one image: the workers import the same code
    head, worker = services["ray-head"]["command"], services["ray-worker"]["command"]
    assert head[:3] == ["ray", "start", "--head"] and "--port=6379" in head and head[-1] == "--block"
    assert worker[:2] == ["ray", "start"] and "--address=ray-head:6379" in worker and worker[-1] == "--block"
    for name in ("ray-head", "ray-worker"):  # Ray's workers at the node's priority, not nice 15
        assert services[name]["environment"][RAY_NICENESS_ENV] == RAY_WORKER_NICENESS, name
    run = services["experiments"]["command"]
    assert run[0] == "xt28-experiments"
    args = _parser().parse_args(run[1:])  # our CLI takes it as written
    assert args.cmd == "all" and args.ray == "ray-head:6379" and str(args.out) == "/results"


def test_ray_start_knows_every_flag_the_services_give_it():
    import shutil
    import subprocess
    import sys

    ray_cli = shutil.which("ray") or str(Path(sys.executable).parent / "ray")
    usage = subprocess.run([ray_cli, "start", "--help"], capture_output=True, text=True, check=True).stdout
    services = yaml.safe_load(COMPOSE.read_text())["services"]
    for name in ("ray-head", "ray-worker"):
        for flag in services[name]["command"][2:]:
            assert f"{flag.split('=')[0]} " in usage, (name, flag)
