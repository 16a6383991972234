"""The registry of experiments and the runner: run one, write its CSVs, table, figures and summary.

Results of experiment ``NAME`` for actor tag ``TAG`` (``classical`` or ``policy``)
land in ``<out>/NAME/TAG/``: ``summary.json`` (metrics, paper values, command,
actor, wall time), ``table.md``, ``episodes.csv`` (one row per episode),
further ``<table>.csv`` and the figures.
"""

from __future__ import annotations

import csv
import json
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

from xt28_policy.actor import PackedActor, pack_actor, resolve_spec
from xt28_policy.experiments import bump, domain, obstacles, route, slopes
from xt28_policy.experiments.base import Context, Outcome
from xt28_policy.experiments.common import ExperimentError, user_terrain
from xt28_policy.parallel import Workers
from xt28_sim.terrain_spec import PackedTerrain

DEFAULT_OUT = Path("docs/results")
#: the experiments on scanned terrain, which ``--terrain`` can give another terrain
SCANNED_EXPERIMENTS = ("rough", "route", "domain")
POLICY_DIR = Path(__file__).resolve().parent.parent / "data" / "policy"


@dataclass(frozen=True)
class Experiment:
    """A registered experiment: its CLI name, title, paper section and run function."""

    name: str
    title: str
    section: str
    run: Callable[[Context], Outcome]


EXPERIMENTS: dict[str, Experiment] = {e.name: e for e in (
    Experiment("bump", bump.TITLE, "VI", bump.run),
    Experiment("slopes", slopes.TITLE, "VI-A", slopes.run),
    Experiment("boulders", "Procedural boulders", "VI-B", obstacles.run_boulders),
    Experiment("rough", "Scanned patch with the densest large boulders", "VI-B", obstacles.run_rough),
    Experiment("route", route.TITLE, "VI-C", route.run),
    Experiment("domain", domain.TITLE, "VI-D", domain.run),
)}


def get_experiment(name: str) -> Experiment:
    if name not in EXPERIMENTS:
        raise ExperimentError(f"unknown experiment '{name}'; expected one of {', '.join(EXPERIMENTS)} (or 'all')")
    return EXPERIMENTS[name]


def find_policy(folder: Path = POLICY_DIR) -> Path | None:
    """The exported policy in ``folder`` (the newest ``*.json`` of format ``xt28-actor``), or None."""
    if not folder.is_dir():
        return None
    found = []
    for meta in folder.glob("*.json"):
        try:
            ok = json.loads(meta.read_text()).get("format") == "xt28-actor" and meta.with_suffix(".pt").is_file()
        except (OSError, ValueError, AttributeError):
            ok = False
        if ok:
            found.append(meta)
    return max(found, key=lambda p: p.stat().st_mtime).with_suffix(".pt") if found else None


def actor_tag(spec: str) -> str:
    """The results folder of an actor: ``classical``, ``classical_<file stem>`` for a configured controller
    (``classical:FILE.json``), else ``policy``."""
    from xt28_policy.actor import classical_config_path

    if (config := classical_config_path(spec)) is not None:
        return f"classical_{config.stem}"
    return "classical" if spec == "classical" else "policy"


def display_path(spec: str) -> str:
    """``spec`` as written into results: relative to the working directory when inside it, else its file name
    (a configured controller's ``classical:FILE.json`` with its file so)."""
    from xt28_policy.actor import CLASSICAL_CONFIG, classical_config_path

    if spec == "classical":
        return spec
    if (config := classical_config_path(spec)) is not None:
        return CLASSICAL_CONFIG + display_path(str(config))
    p = Path(spec).resolve()
    try:
        return str(p.relative_to(Path.cwd().resolve()))
    except ValueError:
        return p.name


def describe_actor(spec: str) -> dict:
    """Load the actor once (so that a bad file fails here, naming it) and describe it for the report.

    Raises:
        ExperimentError: the spec is neither ``classical``, nor ``classical:FILE.json`` with a valid file, nor a
            loadable exported actor.
    """
    from xt28_policy.actor import is_classical, load_actor
    from xt28_policy.errors import Xt28PolicyError

    if not is_classical(spec) and not Path(spec).exists():
        raise ExperimentError(f"actor '{spec}' not found; expected 'classical', 'classical:FILE.json' (a "
                              "controller configuration) or the path of an exported actor (<name>.pt with "
                              "<name>.json beside it)")
    try:
        actor = load_actor(spec)
    except Xt28PolicyError as exc:
        raise ExperimentError(f"actor '{spec}' cannot be loaded: {exc}") from exc
    meta = getattr(actor, "metadata", {}) or {}
    return {"spec": display_path(spec), "name": actor.name, "has_value": callable(getattr(actor, "value", None)),
            "num_timesteps": meta.get("num_timesteps"), "lesson": meta.get("lesson"),
            "train_wall_s": meta.get("train_wall_s")}


def command_of(name: str, spec: str, quick: bool, seed: int, terrain: str | None) -> str:
    parts = ["xt28-experiments", "run", name, "--actor", display_path(spec), "--seed", str(seed)]  # (any backend)
    if quick:
        parts.append("--quick")
    if terrain:
        parts += ["--terrain", terrain]
    return " ".join(parts)


def _write_csv(path: Path, rows: list[dict]) -> None:
    if not rows:
        path.write_text("")
        return
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def markdown_table(summary: dict) -> str:
    lines = [f"{summary['title']} — {summary['actor']['name']}", "", "| metric | paper | measured |", "|---|---|---|"]
    esc = [{k: str(v).replace("|", "\\|") for k, v in m.items()} for m in summary["metrics"]]
    lines += [f"| {m['label']} | {m['paper']} | {m['value']} |" for m in esc]
    return "\n".join(lines) + "\n"


def run_experiment(name: str, actor_spec: str | PackedActor = "classical", quick: bool = False,
                   workers: int | None = None, seed: int = 0, out_root: Path = DEFAULT_OUT,
                   terrain: str | PackedTerrain | None = None,
                   actor_info: dict | None = None, display: str | None = None, ray: str | None = None) -> dict:
    """Run experiment ``name`` with ``actor_spec`` (a spec, or one packed with its files, ``pack_actor``); write its
    files; return its summary (also ``summary.json``).

    ``display``: how the actor is named in the command written to the results (default: ``actor_spec``).
    ``ray``: run the episodes as Ray tasks ("": Ray embedded here, else a cluster address; see
    :mod:`xt28_policy.parallel`); the numbers are the same as with local processes.
    """
    exp = get_experiment(name)
    if terrain is not None and name not in SCANNED_EXPERIMENTS:
        raise ExperimentError(f"--terrain applies to the scanned-terrain experiments {', '.join(SCANNED_EXPERIMENTS)}, "
                              f"not to '{name}'")
    packed_terrain = None if terrain is None else terrain if isinstance(terrain, PackedTerrain) \
        else user_terrain(terrain)
    terrain_key, terrain_dem = (packed_terrain.key, packed_terrain.dem) if packed_terrain else (None, b"")
    if isinstance(actor_spec, PackedActor):
        spec = actor_spec
        info = actor_info or describe_actor(spec.spec)
    else:
        info = actor_info or describe_actor(actor_spec)
        spec = pack_actor(resolve_spec(actor_spec))  # (its files travel with the episodes, to any machine)
    workers = workers or os.cpu_count() or 1
    out_dir = Path(out_root) / name / actor_tag(spec.spec)
    out_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    backend = Workers(int(workers), ray)
    outcome = exp.run(Context(spec, quick, backend, int(seed), out_dir, terrain_key, terrain_dem))
    wall = time.perf_counter() - t0
    _write_csv(out_dir / "episodes.csv", [r.row() for r in outcome.episodes])
    for table, rows in outcome.tables.items():
        _write_csv(out_dir / f"{table}.csv", rows)
    n_episodes = outcome.n_episodes if outcome.n_episodes is not None else len(outcome.episodes)
    summary = {
        "experiment": name, "title": exp.title, "section": exp.section, "actor": info, "quick": quick,
        "seed": seed, "workers": workers, "backend": backend.describe(), "wall_s": round(wall, 1),
        "n_episodes": n_episodes,
        "command": command_of(name, display or spec.spec, quick, seed, packed_terrain.spec if packed_terrain else None),
        "notes": outcome.notes,
        "figures": outcome.figures, "metrics": [asdict(m) for m in outcome.metrics],
    }
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=1, ensure_ascii=False) + "\n")
    (out_dir / "table.md").write_text(markdown_table(summary))
    return summary
