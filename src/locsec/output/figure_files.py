"""Figure files: a drawn :class:`matplotlib.figure.Figure` as PNG and PDF bytes
(:func:`render`), written atomically (:func:`write_rendered`, :func:`save`). The figures
themselves are drawn by :mod:`locsec.output.plotting`, which re-exports these."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["render", "save", "write_rendered"]

#: No creation date or software version in the files, so that the same figure gives the same
#: bytes (the results folders are compared bit for bit).
_METADATA: dict[str, dict[str, None]] = {
    "png": {"Software": None},
    "pdf": {"CreationDate": None, "Creator": None, "Producer": None},
}


def render(fig: Figure) -> dict[str, bytes]:
    """The bytes of ``fig`` as PNG and as PDF (150 dpi, no date or version), and close it.

    The layout is computed for the PNG and kept for the PDF (a second constrained-layout pass
    costs as much as the drawing and gives the same positions)."""
    import io

    data = {}
    for ext in ("png", "pdf"):
        buffer = io.BytesIO()
        fig.savefig(buffer, dpi=150, format=ext, metadata=_METADATA[ext])
        data[ext] = buffer.getvalue()
        fig.set_layout_engine("none")
    import matplotlib.pyplot as plt  # loaded already: the figure was drawn with it

    plt.close(fig)
    return data


def write_rendered(data: Mapping[str, bytes], out_dir: str | Path, stem: str) -> list[Path]:
    """Write :func:`render`'s bytes as ``stem.png`` and ``stem.pdf`` into ``out_dir``
    atomically."""
    from locsec.store import atomic_path, inside  # local: io imports nothing from here

    paths = []
    for ext, payload in data.items():
        target = inside(out_dir, f"{stem}.{ext}")
        with atomic_path(target) as tmp:
            tmp.write_bytes(payload)
        paths.append(target)
    return paths


def save(fig: Figure, out_dir: str | Path, stem: str) -> list[Path]:
    """Write ``stem.png`` and ``stem.pdf`` into ``out_dir`` atomically and close the figure."""
    return write_rendered(render(fig), out_dir, stem)
