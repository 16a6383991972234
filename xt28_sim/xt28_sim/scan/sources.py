"""Attribution of the third-party scans (from the scans' own SOURCES.md), kept with every derived terrain."""

from __future__ import annotations

from pathlib import Path

SCAN_SOURCES: dict[str, str] = {
    "chablais3": (
        "Derived from chablais3.laz: R package lidaRtRee, inst/extdata/las_chablais3.laz "
        "(RIEGL LMS-Q560 airborne laser scan, 2009, Chablais, French Alps; data (c) INRAE; package GPL-3)"
    ),
    "bcts_4": (
        "Derived from bcts_4.laz: R package lasR, inst/extdata/bcts/bcts_4.laz "
        "(airborne laser scan, BC Timber Sales, British Columbia; package GPL-3)"
    ),
    "bcts_1": (
        "Derived from bcts_1.laz: R package lasR, inst/extdata/bcts/bcts_1.laz "
        "(airborne laser scan, BC Timber Sales, British Columbia, neighbouring tile of bcts_4; package GPL-3)"
    ),
}


def source_for(path: str | Path) -> str:
    """The attribution line for a scan file: the known one for the shipped scans, else the file name."""
    stem = Path(path).stem
    return SCAN_SOURCES.get(stem, f"Derived from {Path(path).name}")
