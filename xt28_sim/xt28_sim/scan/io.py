"""Reading point clouds: LAS/LAZ through laspy (lazrs backend), PLY/PCD/XYZ through open3d.

Every reader returns a :class:`PointCloud`; every failure (missing file,
unsupported extension, corrupt or truncated file, no points) is a
:class:`~xt28_sim.errors.ScanError` whose message names the file and says what
was expected.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from xt28_sim.errors import ScanError, require

LAS_SUFFIXES = (".las", ".laz")
OPEN3D_SUFFIXES = (".ply", ".pcd", ".xyz", ".xyzn", ".xyzrgb", ".pts")
SUPPORTED_SUFFIXES = LAS_SUFFIXES + OPEN3D_SUFFIXES

# GeoTIFF keys (GeoKeyDirectoryTag, LAS record 34735) that carry EPSG codes.
_GEOKEY_PROJECTED_CRS = 3072
_GEOKEY_GEOGRAPHIC_CRS = 2048
_GEOKEY_USER_DEFINED = 32767
_WKT_RECORD_IDS = (2112,)  # OGC WKT coordinate system VLR


@dataclass(frozen=True)
class PointCloud:
    """A point cloud in projected metres.

    Attributes:
        xyz: (N, 3) float64, metres (x east, y north, z up) in ``crs``.
        classification: (N,) uint8 ASPRS classes (2 = ground), or None when the file has none.
        crs: coordinate reference system, e.g. ``"EPSG:3005"``; ``""`` when the file does not say.
        path: the file it was read from (for messages).
    """

    xyz: np.ndarray
    classification: np.ndarray | None
    crs: str
    path: str

    def __len__(self) -> int:
        return int(self.xyz.shape[0])

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the points [m]."""
        lo, hi = self.xyz[:, :2].min(axis=0), self.xyz[:, :2].max(axis=0)
        return (float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]))

    def without_classification(self) -> PointCloud:
        """The same points with the classification dropped (to exercise the ground filter)."""
        return PointCloud(self.xyz, None, self.crs, self.path)

    def crop(self, x_min: float, x_max: float, y_min: float, y_max: float) -> PointCloud:
        """The points with x in [x_min, x_max] and y in [y_min, y_max] [m]."""
        x, y = self.xyz[:, 0], self.xyz[:, 1]
        keep = (x >= x_min) & (x <= x_max) & (y >= y_min) & (y <= y_max)
        cls = None if self.classification is None else self.classification[keep]
        return PointCloud(self.xyz[keep], cls, self.crs, self.path)


def read_cloud(path: str | Path) -> PointCloud:
    """Read a LAS/LAZ/PLY/PCD/XYZ point cloud.

    Raises:
        ScanError: the file is missing, has an unsupported extension, cannot be
            decoded, or holds no finite points.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    require(
        suffix in SUPPORTED_SUFFIXES,
        ScanError,
        f"point cloud '{path}': unsupported extension '{path.suffix}'; expected one of {', '.join(SUPPORTED_SUFFIXES)}",
    )
    require(
        path.is_file(), ScanError, f"point cloud '{path}' does not exist; give the path of a LAS/LAZ/PLY/PCD/XYZ file"
    )
    cloud = _read_las(path) if suffix in LAS_SUFFIXES else _read_open3d(path)
    finite = np.all(np.isfinite(cloud.xyz), axis=1)
    if not finite.all():
        cls = None if cloud.classification is None else cloud.classification[finite]
        cloud = PointCloud(cloud.xyz[finite], cls, cloud.crs, cloud.path)
    require(len(cloud) > 0, ScanError, f"point cloud '{path}' is empty (0 finite points); expected a scan with points")
    return cloud


def _read_las(path: Path) -> PointCloud:
    import laspy

    try:
        las = laspy.read(str(path), laz_backend=_laz_backend(path))
        xyz = np.column_stack([np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)]).astype(np.float64)
        has_class = "classification" in las.point_format.dimension_names
        cls = np.asarray(las.classification, dtype=np.uint8) if has_class else None
        header = las.header
    except Exception as exc:  # laspy/lazrs raise a zoo of types for truncated or corrupt data
        raise ScanError(f"point cloud '{path}' is not a readable LAS/LAZ file (truncated or corrupt?): {exc}") from exc
    require(
        xyz.shape[0] == int(header.point_count),
        ScanError,
        f"point cloud '{path}': header promises {header.point_count} points but {xyz.shape[0]} could be read "
        "(truncated file?)",
    )
    if xyz.shape[0]:
        tol = np.asarray(header.scales, dtype=float)
        lo, hi = np.asarray(header.mins) - tol, np.asarray(header.maxs) + tol
        outside = int(np.sum(np.any((xyz < lo) | (xyz > hi), axis=1)))
        require(
            outside == 0,
            ScanError,
            f"point cloud '{path}' is corrupt: {outside} of {xyz.shape[0]} decoded points lie outside the "
            "header's bounding box; expected an intact LAS/LAZ file",
        )
    if cls is not None and not np.any(cls):
        cls = None  # all class 0 = "never classified": treat as unclassified
    return PointCloud(xyz, cls, las_crs(header), str(path))


def _laz_backend(path: Path):
    if path.suffix.lower() != ".laz":
        return None
    import laspy

    return laspy.LazBackend.Lazrs


def las_crs(header) -> str:
    """CRS text of a LAS header: ``EPSG:<code>`` from pyproj or the GeoTIFF keys, else the WKT, else ``""``."""
    try:
        crs = header.parse_crs()
        if crs is not None:
            auth = crs.to_authority()
            return f"{auth[0]}:{auth[1]}" if auth else crs.to_wkt()
    except Exception:  # pyproj is optional; fall back to reading the VLRs ourselves
        pass
    wkt = ""
    for vlr in list(header.vlrs) + list(getattr(header, "evlrs", None) or []):
        keys = getattr(vlr, "geo_keys", None)
        if keys:
            codes = {k.id: k.value_offset for k in keys if k.tiff_tag_location == 0}
            for key in (_GEOKEY_PROJECTED_CRS, _GEOKEY_GEOGRAPHIC_CRS):
                code = codes.get(key)
                if code and code != _GEOKEY_USER_DEFINED:
                    return f"EPSG:{code}"
        if getattr(vlr, "record_id", None) in _WKT_RECORD_IDS and not wkt:
            raw = getattr(vlr, "record_data", b"") or getattr(vlr, "string", b"")
            wkt = raw.decode("ascii", "replace").rstrip("\x00").strip() if isinstance(raw, bytes) else str(raw)
    return wkt


def _read_open3d(path: Path) -> PointCloud:
    import open3d as o3d

    try:
        pcd = o3d.io.read_point_cloud(str(path), format="auto", print_progress=False)
        xyz = np.asarray(pcd.points, dtype=np.float64).reshape(-1, 3)
    except Exception as exc:
        raise ScanError(f"point cloud '{path}' could not be read by open3d: {exc}") from exc
    return PointCloud(xyz, None, "", str(path))
