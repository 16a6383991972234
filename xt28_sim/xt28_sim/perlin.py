"""Gradient (Perlin) noise on a regular grid, in numpy.

Classic Perlin noise (Perlin 1985, with the quintic fade of the 2002 revision):
random unit gradients on an integer lattice, dot products with the offsets to
the four lattice corners, blended with the fade curve.  Octaves are summed with
halving wavelength and amplitude ``persistence**k``.
"""

from __future__ import annotations

import numpy as np


def _fade(t: np.ndarray) -> np.ndarray:
    return t * t * t * (t * (t * 6.0 - 15.0) + 10.0)


def perlin_octave(shape: tuple[int, int], cell_px: float, rng: np.random.Generator) -> np.ndarray:
    """One octave of noise, roughly in [-1, 1].

    Args:
        shape: output (rows, cols).
        cell_px: lattice spacing in output samples (the noise wavelength).
        rng: source of the random gradients.
    """
    rows, cols = shape
    y = np.arange(rows) / cell_px
    x = np.arange(cols) / cell_px
    ny, nx = int(np.floor(y[-1])) + 2, int(np.floor(x[-1])) + 2
    angles = rng.uniform(0.0, 2.0 * np.pi, size=(ny, nx))
    gx, gy = np.cos(angles), np.sin(angles)

    y0 = np.floor(y).astype(int)
    x0 = np.floor(x).astype(int)
    fy = (y - y0)[:, None]
    fx = (x - x0)[None, :]
    Y0, X0 = y0[:, None], x0[None, :]

    def corner(dy: int, dx: int) -> np.ndarray:
        return gx[Y0 + dy, X0 + dx] * (fx - dx) + gy[Y0 + dy, X0 + dx] * (fy - dy)

    u, v = _fade(fx), _fade(fy)
    top = corner(0, 0) * (1 - u) + corner(0, 1) * u
    bottom = corner(1, 0) * (1 - u) + corner(1, 1) * u
    return np.sqrt(2.0) * (top * (1 - v) + bottom * v)


def perlin(
    shape: tuple[int, int],
    wavelength_px: float,
    rng: np.random.Generator,
    octaves: int = 4,
    persistence: float = 0.5,
) -> np.ndarray:
    """Fractal noise: ``octaves`` octaves from ``wavelength_px`` down, normalised to max |z| = 1."""
    total = np.zeros(shape)
    amplitude, wavelength = 1.0, float(wavelength_px)
    for _ in range(octaves):
        if wavelength < 2.0:
            break
        total += amplitude * perlin_octave(shape, wavelength, rng)
        amplitude *= persistence
        wavelength /= 2.0
    peak = np.abs(total).max()
    return total / peak if peak > 0 else total
