"""metrics.csv of a sweep, byte for byte as xtask/src/sweep/table.rs writes it: the grid
values under their names, the metrics, then the error of a failed run (empty when it ran)."""

from __future__ import annotations

from . import grid, metrics

ERROR_COLUMN = "error"


def _field(s: str) -> str:
    s = s.replace("\n", " ").replace("\r", " ")
    if "," in s or '"' in s:
        return '"' + s.replace('"', '""') + '"'
    return s


def render(axes, points, outcomes) -> str:
    """The CSV text; outcomes[i] is (metrics, None) or (None, error) for points[i]."""
    lines = [",".join([a.name for a in axes] + list(metrics.KEYS) + [ERROR_COLUMN])]
    for point, (row, error) in zip(points, outcomes):
        cells = [grid.text(v) for v in point]
        if error is None:
            cells += [grid.text(v) for v in row] + [""]
        else:
            cells += [""] * len(metrics.KEYS) + [_field(error)]
        lines.append(",".join(cells))
    return "\n".join(lines) + "\n"
