"""The contract between the runner and an experiment module: its context in, its metrics and files out."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from xt28_policy.actor import PackedActor
from xt28_policy.experiments.common import EpisodeResult, register_dem
from xt28_policy.parallel import Workers


@dataclass(frozen=True)
class Context:
    """What an experiment run is given.

    Attributes:
        actor_spec: the actor packed with its files (``xt28_policy.actor.PackedActor`` of ``"classical"``,
            ``"classical:FILE.json"`` or the path of an exported actor): the episodes load it wherever they run
            (``experiments.common.actor_in_process``); a spec string works as well, where its files are.
        quick: few episodes and cases, short episodes (tests, development).
        workers: where the episodes run (local processes or Ray tasks, :class:`~xt28_policy.parallel.Workers`).
        seed: the run seed every start, target and reset seed derives from.
        out_dir: folder of this experiment and actor (figures and CSVs go there).
        terrain: the key of a terrain replacing the experiment's scanned one (None: its own), from
            ``experiments.common.user_terrain``: ``shipped:<name>`` or ``dem:<stem>-<digest>``.
        terrain_dem: a ``dem:`` terrain's DEM file contents, which its :class:`EnvSpec` s carry.
    """

    actor_spec: PackedActor | str
    quick: bool
    workers: Workers
    seed: int
    out_dir: Path
    terrain: str | None = None
    terrain_dem: bytes = field(default=b"", repr=False)

    def scanned_terrain(self, default: str) -> tuple[str, bytes]:
        """The key of the experiment's scanned terrain (the given one, else the shipped ``default``) and the DEM
        its env specs carry (``EnvSpec.dem``)."""
        if not self.terrain:
            return f"shipped:{default}", b""
        register_dem(self.terrain, self.terrain_dem)  # (build_terrain of this process reads it too)
        return self.terrain, self.terrain_dem


@dataclass(frozen=True)
class Metric:
    """One row of an experiment's table: a key, what it measures, the value measured, and the paper's value."""

    key: str
    label: str
    value: str
    paper: str = "—"


@dataclass
class Outcome:
    """What an experiment returns to the runner.

    Attributes:
        metrics: the table rows, in order.
        episodes: every episode run (written to ``episodes.csv``).
        tables: extra CSV tables, name -> rows (dicts with the same keys).
        figures: file names (in ``out_dir``) of the figures written.
        notes: setup details worth a line in the report.
        n_episodes: episodes (or route legs) run, when not ``len(episodes)``.
    """

    metrics: list[Metric]
    episodes: list[EpisodeResult] = field(default_factory=list)
    tables: dict[str, list[dict]] = field(default_factory=dict)
    figures: list[str] = field(default_factory=list)
    notes: str = ""
    n_episodes: int | None = None
