"""Build a report: read and analyse the inputs, write every section, then the manifest."""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from rig.analysis.models import MODELS
from rig.analysis.pipeline import (
    ALL_MODELS,
)
from rig.core.errors import InputError
from rig.core.files import json_safe
from rig.report.constants import PAPER_FREQUENCY_HZ
from rig.report.data import analyse_data, fit_tests, load_data, validation_study
from rig.report.document import Document, NotDrawn
from rig.report.figures import Writer
from rig.report.sections import Page, ReportInput, validation_json, write_sections
from rig.report.select import fmt_hz, frequency_groups


@dataclass(frozen=True)
class ReportResult:
    """What :func:`build_report` wrote."""

    out: Path
    files: tuple[str, ...]
    figures: tuple[str, ...]
    not_drawn: tuple[NotDrawn, ...]
    n_tests: int
    n_validation: int


def parse_currents(text: str) -> tuple[float, ...]:
    """The ``--currents`` option: comma-separated amperes, each finite and >= 0."""
    out = []
    for part in text.split(","):
        s = part.strip()
        if not s:
            continue
        try:
            c = float(s)
        except ValueError:
            raise InputError(f"--currents: {s!r} is not a number of amperes "
                             "(expected e.g. 0.2,1.0)") from None
        if not math.isfinite(c) or c < 0:
            raise InputError(f"--currents: {s!r} must be a finite current >= 0 A")
        out.append(c)
    if not out:
        raise InputError("--currents: no current given (expected e.g. 0.2,1.0)")
    return tuple(out)


MANIFEST = "report.json"


def prepare_output(out: Path, force: bool) -> None:
    """Refuse an output folder that already holds files unless ``force``; create it.

    With ``force``, the files a previous report listed in its ``report.json`` are removed first
    (so no stale figure survives); other files are left alone.
    """
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: exists and is not a folder")
    if out.is_dir():
        present = sorted(p.name for p in out.iterdir())
        if present and not force:
            raise InputError(f"{out}: folder already holds {len(present)} file(s) "
                             f"(e.g. {present[0]}); use --force to overwrite")
        man = out / MANIFEST
        if force and man.is_file():
            try:
                old = json.loads(man.read_text(encoding="utf-8")).get("files", [])
            except (OSError, ValueError, AttributeError):
                old = []
            for name in old:
                if isinstance(name, str) and "/" not in name and name not in ("", ".", ".."):
                    (out / name).unlink(missing_ok=True)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise InputError(f"{out}: cannot create the folder ({err.strerror})") from None


def build_report(
    path: str | os.PathLike[str],
    out: str | os.PathLike[str],
    *,
    validate: str | os.PathLike[str] | None = None,
    models: Sequence[str] = ALL_MODELS,
    frequency_hz: float | None = None,
    currents: Sequence[float] | None = None,
    force: bool = False,
    offset: bool = True,
    timing_repeats: int = 3,
    progress: Callable[[str], None] | None = None,
    workers: int | None = None,
) -> ReportResult:
    """Analyse ``path`` (and ``validate``) and write the report into the folder ``out``."""
    models = tuple(models)
    bad = [m for m in models if m not in MODELS]
    if bad or not models:
        raise InputError(f"models: unknown {', '.join(map(repr, bad)) or '(none)'} "
                         f"(expected some of {', '.join(MODELS)})")
    if frequency_hz is not None and not (math.isfinite(frequency_hz) and frequency_hz > 0):
        raise InputError(f"--frequency: expected a positive number of hertz, got {frequency_hz}")
    outp = Path(out)
    src = Path(path)
    if not src.exists():
        raise InputError(f"{path}: no such file or folder")
    if validate is not None and not Path(validate).exists():
        raise InputError(f"{validate}: no such file or folder (--validate)")
    from rig.core.files import check_output

    check_output(outp, "--out", folder=True)
    if outp.is_dir() and any(outp.iterdir()) and not force:
        prepare_output(outp, force)  # refuses, naming a file already there
    say = progress or (lambda _msg: None)

    say(f"reading {path}")
    data = load_data(src)
    prepared, skipped = analyse_data(data, models, offset, fit=False)
    if not prepared:
        reasons = "; ".join(f"{Path(s).name}: {r}" for s, r in skipped[:2])
        raise InputError(f"{path}: no sinusoidal test could be analysed ({reasons})")
    prepare_output(outp, force)  # the folder appears only once the input has been read
    f_req = frequency_hz if frequency_hz is not None else PAPER_FREQUENCY_HZ
    if frequency_hz is not None:
        groups = [g for g, _ in frequency_groups(prepared)]
        near = min(groups, key=lambda g: abs(math.log(g / frequency_hz)))
        if abs(near - frequency_hz) > 0.05 * frequency_hz:
            raise InputError(f"--frequency {frequency_hz:g}: no identification test near "
                             f"{frequency_hz:g} Hz (tested: "
                             f"{', '.join(fmt_hz(g) for g in groups)} Hz)")
    tests = fit_tests(prepared, models, offset, workers, say)
    study = None
    if validate is not None:
        say(f"reading {validate}")
        study = validation_study(tests, load_data(validate), models, progress=say)

    writer = Writer(outp)
    title = f"Damper characterisation report: {src.name}"
    doc = Document(title)
    r = ReportInput.of(data, tests, skipped, study, models, f_req, frequency_hz is not None,
                       tuple(currents) if currents else None, offset, timing_repeats, say)
    page = Page(doc, writer)
    write_sections(r, page)
    writer.text("report.md", doc.markdown())
    writer.text("report.html", doc.html())
    manifest = {
        "title": title, "source": str(path), "validation_source": str(validate) if validate
        else None, "models": list(models), "frequency_Hz": r.choice_freq,
        "files": [*writer.files, MANIFEST],
        "figures": [{"file": f, "caption": c} for f, c in doc.figures],
        "not_drawn": [{"section": n.section, "what": n.what, "reason": n.reason}
                      for n in doc.not_drawn],
        "tests": [t.to_json() for t in tests],
        "skipped": [{"source": s, "reason": r} for s, r in skipped],
        "validation": validation_json(r),
        "validation_records": page.records_json,
        "table3": [t.__dict__ for t in page.timings],
    }
    writer.text(MANIFEST, json.dumps(json_safe(manifest), indent=1) + "\n")
    return ReportResult(outp, tuple(writer.files), tuple(f for f, _ in doc.figures),
                        tuple(doc.not_drawn), len(tests), len(study.tests) if study else 0)


