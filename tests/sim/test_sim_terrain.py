"""Procedural terrains, boulders, the lessons' presets and the height field the physics sees."""

from __future__ import annotations

import math

import numpy as np
import pytest

from xt28_sim import world
from xt28_sim.constants import GROUND_CLEARANCE_M
from xt28_sim.lessons import IMPASSABLE, LESSONS, get_lesson
from xt28_sim.perlin import perlin_octave
from xt28_sim.terrain import (
    Boulder,
    Terrain,
    boulders_between,
    cap_height_range,
    flat_terrain,
    gaussian_bump_terrain,
    plane_terrain,
)


def test_lesson_terrains_are_70_m_at_0_1_m_within_the_5_m_range():
    for n in (1, 3):
        t = get_lesson(n).base_terrain(np.random.default_rng(n))
        assert t.shape == (700, 700) and t.resolution_m == pytest.approx(0.1)
        x0, x1, y0, y1 = t.extent
        assert x1 - x0 == pytest.approx(69.9) and y1 - y0 == pytest.approx(69.9)
        assert np.ptp(t.heights) <= 5.0 + 1e-9
    hilly = get_lesson(3).base_terrain(np.random.default_rng(0))
    level = get_lesson(1).base_terrain(np.random.default_rng(0))
    assert np.ptp(hilly.heights) > 3 * np.ptp(level.heights)  # "tougher (hilly)"


def test_height_range_cap():
    z = np.linspace(-6.0, 6.0, 100).reshape(10, 10)
    assert np.ptp(cap_height_range(z)) == pytest.approx(5.0)


def test_boulders_are_semi_ellipsoids_in_the_papers_ranges_between_start_and_target():
    rng = np.random.default_rng(0)
    base = flat_terrain()
    boulders = boulders_between(rng, base, (0.0, 0.0), (20.0, 0.0), 200)
    across = np.array([[2 * b.semi_a, 2 * b.semi_b] for b in boulders])
    heights = np.array([b.height for b in boulders])
    assert across.min() >= 0.5 and across.max() <= 3.5
    assert heights.min() >= 0.25 and heights.max() <= 1.75
    xs = np.array([b.x for b in boulders])
    assert xs.min() > 0.0 and xs.max() < 20.0  # between start and target
    # rasterised: the top of a boulder is its height above its base, the rim is on the ground
    b = Boulder(0.0, 0.0, 1.0, 0.5, 1.2, 0.3, 0.0)
    t = base.with_boulders([b])
    assert t.height_at(0.0, 0.0) == pytest.approx(1.2, abs=0.01)
    assert t.height_at(2.0, 0.0) == 0.0
    assert b.surface(np.array(0.9 * math.cos(0.3)), np.array(0.9 * math.sin(0.3))) == pytest.approx(
        1.2 * math.sqrt(1 - 0.81)
    )


def test_lessons_match_the_curriculum():
    assert [LESSONS[n].max_steps for n in (1, 2, 3, 4)] == [400, 400, 400, 500]
    assert [LESSONS[n].phi_max_rad for n in (1, 2, 3, 4)] == pytest.approx([math.pi / 3, math.pi / 9, math.pi / 9,
                                                                            math.pi / 3])
    assert sum(g.count for g in LESSONS[2].boulders) == 8
    assert [g.count for g in LESSONS[3].boulders] == [6, 6]
    assert IMPASSABLE.height_range_m[0] > GROUND_CLEARANCE_M


def test_lesson_4_draws_scanned_patches_shipped_with_the_package():
    t = get_lesson(4).base_terrain(np.random.default_rng(0))
    assert t.resolution_m == pytest.approx(0.1) and min(t.shape) >= 690
    assert "bcts" in t.source or "chablais" in t.source or "INRAE" in t.source


def test_plane_incline_and_gaussian_bump():
    plane = plane_terrain(18.0, uphill_heading_rad=0.0, size_m=20.0)
    assert plane.height_at(5.0, 3.0) - plane.height_at(0.0, 3.0) == pytest.approx(5.0 * math.tan(math.radians(18)))
    bump = gaussian_bump_terrain(1.0)
    assert bump.heights.max() == pytest.approx(1.0, abs=1e-3)
    assert bump.height_at(0.0, 0.0) == pytest.approx(1.0, abs=1e-3)


@pytest.mark.parametrize("shape", [(300, 300), (200, 350)])
def test_physics_height_field_matches_the_grid(shape):
    rng = np.random.default_rng(1)
    rows, cols = shape
    heights = 0.5 * perlin_octave(shape, 40.0, rng) + 0.02 * np.arange(cols)[None, :]
    terrain = Terrain(heights, 0.1, (3.0, -7.0))
    cid = world.connect()
    _, shape_id = world.build_heightfield(cid, terrain)
    # the shape pool's slots reserved before it (PyBullet's doubling copies a field: world.SHAPE_POOL_RESERVE)
    assert shape_id == world.SHAPE_POOL_RESERVE
    x0, x1, y0, y1 = terrain.extent
    for x, y in rng.uniform([x0 + 1, y0 + 1], [x1 - 1, y1 - 1], size=(25, 2)):
        assert world.surface_height(cid, x, y) == pytest.approx(float(terrain.height_at(x, y)), abs=0.01)
    import pybullet as p

    p.disconnect(cid)


def test_boulder_mesh_is_closed_and_wound_outward():
    from scipy.spatial import ConvexHull

    b = Boulder(x=0.0, y=0.0, base_z=0.0, semi_a=1.2, semi_b=0.7, height=0.9, yaw=0.4)
    verts, tris = b.mesh_vertices(), Boulder.mesh_triangles()
    assert tris.min() == 0 and tris.max() == len(verts) - 1
    assert len(tris) == 2 * len(verts) - 4  # a closed triangulated surface of genus 0
    edges = {}
    for a, c, d in tris:  # every directed edge once, and its reverse once: closed and consistently wound
        for e in ((a, c), (c, d), (d, a)):
            edges[e] = edges.get(e, 0) + 1
    assert all(n == 1 for n in edges.values()) and all((j, i) in edges for i, j in edges)
    centre = verts.mean(axis=0)
    normals = np.cross(verts[tris[:, 1]] - verts[tris[:, 0]], verts[tris[:, 2]] - verts[tris[:, 0]])
    assert (np.einsum("ij,ij->i", normals, verts[tris].mean(axis=1) - centre) > 0).all()
    # the same solid as its convex hull
    assert np.isclose(ConvexHull(verts).area, 0.5 * np.linalg.norm(normals, axis=1).sum())
