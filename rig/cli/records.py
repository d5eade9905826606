"""Non-periodic records on the command line: the tables ``rig fit`` and ``rig predict`` print.

The fits and predictions themselves are in :mod:`rig.analysis.records`.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from rig.analysis.timedomain import RecordPrediction


def print_records(entries: Sequence[Mapping[str, Any]]) -> None:
    """A table of the time-domain fits: force error (eq 27) and correlation per model."""
    from rich.console import Console
    from rich.table import Table

    if not entries:
        return
    models: list[str] = []
    for e in entries:
        models += [m for m in e["models"] if m not in models]
    table = Table(title="rig fit, non-periodic records (time domain): force error / correlation")
    for col in ("record", "scored", "input", *models):
        table.add_column(col, justify="left" if col in ("record", "input") else "right")
    for e in entries:
        row = [Path(e["source"]).name, f"{e['scored']}/{e['excluded']['total']}", e["input"]]
        for m in models:
            f = e["models"].get(m)
            row.append("-" if f is None else
                       f"{100 * f['force_error']:.1f}% / {f['correlation']:.3f}"
                       + ("" if f["converged"] else "*"))
        table.add_row(*row)
    con = Console(file=sys.stdout, width=None if sys.stdout.isatty() else 160)
    con.print(table)
    for e in entries:
        ex = e["excluded"]
        parts = []
        if ex["rest_head_s"] > 0 or ex["rest_tail_s"] > 0:
            parts.append(f"rest {ex['rest_head_s']:.2f} s before, {ex['rest_tail_s']:.2f} s after")
        if ex["saturated"]:
            parts.append(f"{ex['saturated']} saturated samples at {ex['saturation_N']:.6g} N")
        if ex["clipped_tail_from_s"] is not None:
            parts.append(f"clipped tail from t = {ex['clipped_tail_from_s']:.3f} s")
        con.print(f"  {Path(e['source']).name}: left out {ex['excluded']} samples"
                  + (f" ({'; '.join(parts)})" if parts else ""), markup=False)


def print_predictions(preds: Sequence[RecordPrediction],
                      errors: Sequence[Mapping[str, Any]]) -> None:
    """One line per record and model."""
    for p in preds:
        print(f"predicted {Path(p.source).name} with {p.model}: force error "
              f"{100 * p.force_error:.1f}%, correlation {p.correlation:.3f} ({p.origin})")
    for e in errors:
        print(f"not predicted {Path(e['source']).name} with {e['model']}: {e['error']}")
