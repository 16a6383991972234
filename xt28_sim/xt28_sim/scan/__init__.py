"""Terrains from real laser scans: point cloud -> ground -> DEM -> simulator terrain.

Modules: :mod:`.io` (read LAS/LAZ/PLY/PCD/XYZ), :mod:`.ground` (class 2 or CSF),
:mod:`.dem_build` (Delaunay, piecewise-planar grid, far mask, border fill),
:mod:`.patches` (cutting, statistics, selection), :mod:`.preview` (PNG),
:mod:`.pipeline` (all in one call), :mod:`.shipset` / :mod:`.shipped` (the
terrains shipped in ``xt28_sim/data/terrains``), :mod:`.cli` (``xt28-dem``).
"""

from xt28_sim.scan.shipped import load_shipped, load_shipped_dem, manifest, shipped_terrain_path, terrains_dir

__all__ = ["load_shipped", "load_shipped_dem", "manifest", "shipped_terrain_path", "terrains_dir"]
