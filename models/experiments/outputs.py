"""What the experiments write besides their JSON: figures (matplotlib, Agg, written atomically) and
numbers formatted for their reports. Shared by :mod:`models.experiments.reproduce` and the studies it runs."""

import math
from pathlib import Path

from neurodrone_common.atomic import atomic_write

__all__ = ["pyplot", "save_figure", "fmt", "ms", "percent"]


def pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path):
    """Write ``fig`` to ``path`` atomically (120 dpi, tight bounding box; the format from the file's
    suffix) and close it, also when writing fails."""
    path = Path(path)
    try:
        atomic_write(path, lambda file: fig.savefig(file, dpi=120, bbox_inches="tight", format=path.suffix.lstrip(".")))
    finally:
        pyplot().close(fig)


def fmt(value, digits=2):
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (int, float)) and not math.isfinite(value):
        return "—"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def ms(seconds):
    return None if seconds is None else 1000.0 * float(seconds)


def percent(fraction):
    return None if fraction is None else 100.0 * float(fraction)
