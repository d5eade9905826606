"""rig report: the paper's figures and tables from a small simulated campaign (real files and CLI).

The identification set is a 3 x 3 current x frequency campaign and the validation set 3 x 2 tests,
both made by ``rig sim record``; the numbers of the report's tables are checked against
``rig fit --json`` on the same files, and a campaign log written through the log writer checks
the campaign record.
"""

from __future__ import annotations

import json
import math
import re
import shutil
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from rig.cli import main
from rig.core.records import CycleRecord, EventRecord, SampleBlock
from rig.log import TestSetpoint
from rig.recording import read_recordings, write_recording
from rig.report import SECTIONS
from rig.sinks import LogSink

pytestmark = pytest.mark.timeout(240)

IDENT = """\
name = "small-ident"
amplitude_mm = 25.4
currents_A = [0.0, 0.5, 1.0]
frequencies_Hz = [1.5, 2.0, 2.5]
settle_cycles = 1
record_cycles = 3
"""
VALID = """\
name = "small-valid"
amplitude_mm = 25.4
currents_A = [0.0, 0.25, 0.75]
frequencies_Hz = [1.75, 2.25]
settle_cycles = 1
record_cycles = 3
"""
PAPER = ("bingham", "biviscous", "hysteretic_biviscous", "nvep")
FULL_FIGURES = {
    "fig02_cycles.png", "fig02fv_force_velocity.png", "fig03_ceq.png", "fig04_stiffness.png",
    "fig08_hysteretic_biviscous_parameters.png", "fig09_nvep_parameters.png",
    "fig10_bingham_reconstruction.png", "fig11_biviscous_reconstruction.png",
    "fig12_hysteretic_biviscous_reconstruction.png", "fig13_nvep_reconstruction.png",
    "fig15_force_error.png",
    "fig16p_hysteretic_biviscous_interpolated.png", "fig16p_nvep_interpolated.png",
    "fig16_hysteretic_biviscous_prediction.png", "fig17_nvep_prediction.png",
    "fig18_prediction_damping_error.png", "fig19_prediction_force_error.png",
    "campaign_temperature.png",
}


def rig(*args: str) -> int:
    return main(list(args))


@pytest.fixture(scope="module")
def campaign(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Simulated identification and validation sets, their rig fit JSON and their report."""
    root = tmp_path_factory.mktemp("report")
    for name, toml in (("ident", IDENT), ("valid", VALID)):
        (root / f"{name}.toml").write_text(toml)
        assert rig("sim", "record", str(root / f"{name}.toml"), "--rate", "1000", "--seed", "3",
                   "--out", str(root / name)) == 0
    fit_json = root / "fit.json"
    assert rig("fit", str(root / "ident"), "--models", "paper", "--json", str(fit_json),
               "--validate", str(root / "valid"), "--quiet") == 0
    out = root / "rep"
    assert rig("report", str(root / "ident"), "--validate", str(root / "valid"), "--models",
               "paper", "--out", str(out), "--timing-repeats", "1", "--quiet") == 0
    return {"root": root, "ident": root / "ident", "valid": root / "valid", "fit": fit_json,
            "out": out}


def png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", f"{path.name} is not a PNG"
    assert data[12:16] == b"IHDR"
    w, h = struct.unpack(">II", data[16:24])
    return w, h


def md_tables(text: str) -> dict[str, tuple[list[str], list[list[str]]]]:
    """Every table of report.md under its bold caption (the line before it)."""
    lines = text.splitlines()
    out: dict[str, tuple[list[str], list[list[str]]]] = {}
    i = 0
    while i < len(lines):
        if lines[i].startswith("| ") and i + 1 < len(lines) and lines[i + 1].startswith("|---"):
            cap = lines[i - 2].strip("*") if i >= 2 else ""
            header = [c.strip() for c in lines[i].strip("|").split(" | ")]
            rows = []
            j = i + 2
            while j < len(lines) and lines[j].startswith("| "):
                rows.append([c.strip() for c in lines[j].strip()[2:-2].split(" | ")])
                j += 1
            out[cap] = (header, rows)
            i = j
        else:
            i += 1
    return out


def table(text: str, caption_start: str) -> list[dict[str, str]]:
    found = [k for k in md_tables(text) if k.startswith(caption_start)]
    assert len(found) == 1, (caption_start, list(md_tables(text)))
    header, rows = md_tables(text)[found[0]]
    return [dict(zip(header, r, strict=True)) for r in rows]


def close(cell: str, want: float | None, rel: float = 5.1e-6, abs_: float = 0.0) -> bool:
    if want is None or not math.isfinite(want):
        return cell == "-"
    return math.isclose(float(cell), want, rel_tol=rel, abs_tol=abs_)


def stats(vals: list[float]) -> tuple[float, float]:
    mu = sum(vals) / len(vals)
    sd = math.sqrt(sum((v - mu) ** 2 for v in vals) / (len(vals) - 1)) if len(vals) > 1 else 0.0
    return mu, sd


# ----------------------------------------------------------------------------- files


def test_every_figure_is_a_png_of_sensible_size(campaign: dict[str, Path]) -> None:
    out = campaign["out"]
    pngs = {p.name for p in out.glob("*.png")}
    assert pngs == FULL_FIGURES
    for name in sorted(pngs):
        w, h = png_size(out / name)
        size = (out / name).stat().st_size
        assert 700 <= w <= 1800 and 350 <= h <= 900, (name, w, h)
        assert 15_000 < size < 400_000, (name, size)
    man = json.loads((out / "report.json").read_text())
    assert set(man["files"]) == {p.name for p in out.iterdir()}
    assert {f["file"] for f in man["figures"]} == FULL_FIGURES


def test_every_section_and_figure_is_in_markdown_and_html(campaign: dict[str, Path]) -> None:
    md = (campaign["out"] / "report.md").read_text()
    page = (campaign["out"] / "report.html").read_text()
    heads = re.findall(r"^## (.+)$", md, flags=re.M)
    assert heads == list(SECTIONS)
    html_heads = re.findall(r"<h2 id=\"[^\"]+\">(.+?)</h2>", page)
    assert html_heads == list(SECTIONS)
    for name in FULL_FIGURES:
        assert f"]({name})" in md and f'src="{name}"' in page, name
    # the same table cells in both renderings: every Ceq of the Summary table
    for row in table(md, "Tests:"):
        assert f"<td>{row['Ceq [N s/m]']}</td>" in page
    # nothing is missing in a full report except the campaign record of a log
    nd = table(md, "Figures and tables the data did not allow")
    assert [r["figure"] for r in nd] == ["Fig. 14", "campaign record"]
    # the simulated fits reproduce the dissipated energy: Fig. 14 would chart numerical noise
    assert nd[0]["reason"].startswith("every identification damping error is below 0.01 %")
    assert "not a campaign log" in nd[1]["reason"]
    assert "<strong>Not drawn:</strong> campaign record" in page


# ----------------------------------------------------------------------------- numbers


def test_tables_match_rig_fit_json(campaign: dict[str, Path]) -> None:
    md = (campaign["out"] / "report.md").read_text()
    doc = json.loads(campaign["fit"].read_text())
    want = {Path(t["source"]).name: t for t in doc["tests"]}
    rows = table(md, "Tests:")
    assert {r["test"] for r in rows} == set(want) and len(want) == 9
    for r in rows:
        w = want[r["test"]]
        # measured frequency and current at the setpoints' resolution (1.5, 2.0 Hz; 0.5 A)
        assert r["f [Hz]"] == f"{w['frequency_Hz']:.2f}"
        assert r["I [A]"] == f"{w['current_A'] + 0.0:.2f}".replace("-0.00", "0.00")
        assert close(r["X0 [mm]"], 1e3 * w["amplitude_m"], rel=1e-4)
        assert close(r["E [J]"], w["energy_J"])
        assert close(r["Ceq [N s/m]"], w["Ceq_Ns_m"])
        assert close(r["K' [N/m]"], w["Kstorage_N_m"])
        assert close(r["K'' [N/m]"], w["Kloss_N_m"])
        assert int(r["cycles"]) == w["cycles"]
    # identified parameters, offsets and errors of every model
    for model, title in (("bingham", "Bingham"), ("biviscous", "nonlinear biviscous"),
                         ("hysteretic_biviscous", "nonlinear hysteretic"),
                         ("nvep", "nonlinear viscoelastic")):
        prow = table(md, f"Identified parameters, {title}")
        assert len(prow) == 9
        for r in prow:
            m = want[r["test"]]["models"][model]
            for k, v in m["params"].items():
                unit = next(h for h in r if h.startswith(f"{k} ["))
                assert close(r[unit], v, abs_=1e-12), (model, k)
            assert close(r["offset [N]"], m["offset_N"], abs_=1e-9)
            assert close(r["force error [%]"], 100 * m["force_error"], rel=5e-4)
            assert close(r["damping error [%]"], 100 * m["damping_error"], rel=5e-4)
            assert r["converged"] == ("yes" if m["converged"] else "no")
    # the error summary (Figs 14-15): mean (sd) over the zero-field and field tests
    summ = {r["tests"]: r for r in table(md, "Identification errors per model")}
    for label, pick, n in (("zero field (I = 0)", lambda c: abs(c) < 0.01, 3),
                           ("field (I > 0)", lambda c: abs(c) >= 0.01, 6),
                           ("I = 0.50 A", lambda c: abs(c - 0.5) < 0.01, 3)):
        group = [t for t in doc["tests"] if pick(t["current_A"])]
        assert int(summ[f"{label}, force error"]["n"]) == len(group) == n
        for model in PAPER:
            for what, key in (("force error", "force_error"), ("damping error", "damping_error")):
                mu, sd = stats([t["models"][model][key] for t in group])
                cell = summ[f"{label}, {what}"][{"bingham": "Bingham", "biviscous": "biviscous",
                                                 "hysteretic_biviscous": "hyst. biviscous",
                                                 "nvep": "NVEP"}[model]]
                got_mu, got_sd = re.fullmatch(r"(\S+) \((\S+)\)", cell).groups()  # type: ignore
                assert close(got_mu, 100 * mu, rel=5e-4) and close(got_sd, 100 * sd, rel=5e-4,
                                                                    abs_=1e-9)


def test_validation_tables_match_rig_fit_json(campaign: dict[str, Path]) -> None:
    md = (campaign["out"] / "report.md").read_text()
    val = json.loads(campaign["fit"].read_text())["validation"]
    rows = {r["test"]: r for r in table(md, "Prediction errors per validation test")}
    for model, short in (("bingham", "Bingham"), ("hysteretic_biviscous", "hyst. biviscous"),
                         ("nvep", "NVEP")):
        preds = {Path(p["source"]).name: p for p in val[model]["tests"] if "force_error" in p}
        assert set(preds) == set(rows) and len(rows) >= 5
        for name, p in preds.items():
            assert close(rows[name][f"{short} force error [%]"], 100 * p["force_error"], rel=5e-4)
            assert close(rows[name][f"{short} damping error [%]"], 100 * p["damping_error"],
                         rel=5e-4)
        title = {"bingham": "Bingham", "hysteretic_biviscous": "nonlinear hysteretic",
                 "nvep": "nonlinear viscoelastic"}[model]
        for r in table(md, f"Interpolated parameters, {title}"):
            for k, v in preds[r["test"]]["params"].items():
                unit = next(h for h in r if h.startswith(f"{k} ["))
                assert close(r[unit], v, abs_=1e-12)
    # the sim damper is NVEP: its interpolated parameters predict best, Bingham worst
    err = {m: {p["source"]: p["force_error"] for p in val[m]["tests"] if "force_error" in p}
           for m in ("bingham", "hysteretic_biviscous", "nvep")}
    for src, e in err["nvep"].items():
        assert e < err["hysteretic_biviscous"][src] < err["bingham"][src]
    assert max(err["nvep"].values()) < 0.06


def test_table3_times_every_model_at_three_currents(campaign: dict[str, Path]) -> None:
    md = (campaign["out"] / "report.md").read_text()
    rows = {r["model"]: r for r in table(md, "Table 3: time per fit at 2.00 Hz")}
    assert list(rows) == ["Bingham", "biviscous", "hyst. biviscous", "NVEP"]
    header = list(rows["NVEP"])
    assert header[1:4] == ["0.00 A [ms]", "0.50 A [ms]", "1.00 A [ms]"]
    man = json.loads((campaign["out"] / "report.json").read_text())
    t3 = man["table3"]
    assert len(t3) == 12 and all(t["same_result"] for t in t3)
    assert all(0 < t["wall_s"] < 5 and t["n_samples"] >= 400 for t in t3)
    # the exact Bingham fit costs one evaluation; the iterative fits more
    assert rows["Bingham"]["evaluations"] == "1 / 1 / 1"
    assert all(int(n) > 1 for n in rows["NVEP"]["evaluations"].split(" / "))


# ----------------------------------------------------------------------------- missing data


def _strip_current(src: Path, dst: Path) -> None:
    """Copies of the recordings without the current channel and without current metadata."""
    dst.mkdir()
    for rec in read_recordings([src]):
        meta = {k: v for k, v in rec.metadata.items()
                if k != "current_A" and not k.startswith("true_")}
        write_recording(dst / Path(rec.source).name, rec.t, {"x_m": rec.x, "F_N": rec.F}, meta)


def test_unknown_currents_and_no_validation_are_named(campaign: dict[str, Path]) -> None:
    root = campaign["root"]
    src = root / "nocurrent"
    _strip_current(campaign["ident"], src)
    out = root / "rep-nocurrent"
    assert rig("report", str(src), "--models", "hysteretic_biviscous,nvep", "--out", str(out),
               "--timing-repeats", "1", "--quiet") == 0
    md = (out / "report.md").read_text()
    nd = {r["figure"]: r["reason"] for r in table(md, "Figures and tables the data did not allow")}
    for fig in ("Fig. 3", "Fig. 4", "Fig. 8", "Fig. 9"):
        assert "the current is unknown for all 9 tests" in nd[fig]
    for fig in ("Figs. 16-17 (predicted cycles)", "Figs. 18-19 (prediction errors)"):
        assert nd[fig] == "no validation set given (--validate PATH)"
    assert nd["Fig. 10"] == "model 'bingham' not selected (--models)"
    assert ("cannot be told apart: the current is unknown for all 9 tests"
            in nd["Fig. 15a, Fig. 15b"])
    assert "below 0.01 %" in nd["Fig. 14"]
    assert "Fig. 15a, Fig. 15b" in nd and "campaign record" in nd
    assert "temperatures" not in nd  # the T_C channel is kept, so the temperature figure is drawn
    pngs = {p.name for p in out.glob("*.png")}
    assert pngs == {"fig02_cycles.png", "fig02fv_force_velocity.png",
                    "fig12_hysteretic_biviscous_reconstruction.png",
                    "fig13_nvep_reconstruction.png", "fig15_force_error.png",
                    "campaign_temperature.png"}
    errs = {r["tests"]: r for r in table(md, "Identification errors per model")}
    assert set(errs) == {"current unknown, force error", "current unknown, damping error"}
    assert errs["current unknown, force error"]["n"] == "9"
    assert "**Not drawn:** Fig. 3: the current is unknown" in md
    # the same numbers as with the currents: the current is not used by the fits
    full = {r["test"]: r for r in table((campaign["out"] / "report.md").read_text(), "Tests:")}
    for r in table(md, "Tests:"):
        assert r["I [A]"] == "-" and r["Ceq [N s/m]"] == full[r["test"]]["Ceq [N s/m]"]


def test_single_frequency_absent_currents_and_force(campaign: dict[str, Path]) -> None:
    root = campaign["root"]
    single = root / "single"
    single.mkdir()
    for f in campaign["ident"].glob("*_f2.00Hz.csv"):
        shutil.copy(f, single)
    out = root / "rep-single"
    assert rig("report", str(single), "--validate", str(campaign["valid"]), "--models",
               "bingham,nvep", "--currents", "0.3,1.0", "--out", str(out),
               "--timing-repeats", "1", "--quiet") == 0
    md = (out / "report.md").read_text()
    assert "A single frequency was tested, so Fig. 3 has one line." in md
    assert "0.3 A: not tested at 2.00 Hz (tested: 0.00, 0.50, 1.00 A)" in md
    nd = {r["figure"]: r["reason"] for r in table(md, "Figures and tables the data did not allow")}
    assert "lies outside the identified range" in nd["validation of NVEP"]
    assert (out / "fig03_ceq.png").exists() and not (out / "fig17_nvep_prediction.png").exists()
    # the chosen current 1.0 A is drawn alone in Fig. 2
    assert "at 2.00 Hz for 1.00 A." in md
    # --force replaces this report: figures it no longer draws go, files of the user stay
    assert (out / "fig13_nvep_reconstruction.png").exists()
    (out / "notes.txt").write_text("mine")
    assert rig("report", str(single), "--models", "bingham", "--out", str(out), "--force",
               "--timing-repeats", "1", "--quiet") == 0
    assert not (out / "fig13_nvep_reconstruction.png").exists()
    assert not (out / "fig09_nvep_parameters.png").exists()
    assert (out / "fig10_bingham_reconstruction.png").exists()
    assert (out / "notes.txt").read_text() == "mine"
    man: dict[str, Any] = json.loads((out / "report.json").read_text())
    assert man["models"] == ["bingham"] and "notes.txt" not in man["files"]
    assert set(man["files"]) == {p.name for p in out.iterdir()} - {"notes.txt"}


# ----------------------------------------------------------------------------- a campaign log


def _write_log(path: Path, recordings: Path, campaign_toml: str) -> None:
    """A log of the simulated tests as the engine writes one, with a trip and lost frames."""
    rig_toml = (Path(__file__).parents[1] / "rig" / "default_rig.toml").read_text()
    sink = LogSink.create(path, campaign_config=campaign_toml, rig_config=rig_toml,
                          meta={"operator": "pytest"}, sync=False)
    t_wall = 1e9 + 1000.0
    for n, rec in enumerate(read_recordings([recordings])):
        tid = str(rec.metadata["test_id"])
        f = float(rec.metadata["frequency_Hz"])
        cur = float(rec.metadata["current_A"])
        sink.on_test_start(TestSetpoint(tid, cur, f, 0.0254))
        sink.on_event(EventRecord(t_wall + 10 * n, "test_start", f"start {tid}", tid))
        for k, a in enumerate(range(0, len(rec.t), 400)):
            b = min(a + 400, len(rec.t))
            assert rec.I is not None and rec.T is not None
            sink.on_block(SampleBlock(rec.t[a:b], rec.x[a:b], rec.F[a:b], rec.I[a:b],
                                      rec.T[a:b], seq0=k, lost_frames=2 if (n, k) == (1, 2)
                                      else 0))
        n_cyc = round(len(rec.t) * f / 1000.0)
        edges = np.linspace(0, len(rec.t), n_cyc + 1).round().astype(int)
        for c in range(n_cyc):
            s = slice(edges[c], edges[c + 1])
            z = np.zeros(edges[c + 1] - edges[c])
            sink.on_cycle(CycleRecord(tid, c, rec.t[s], rec.x[s], z, z, rec.F[s], f, cur))
        sink.on_test_end(tid, True)
    sink.on_test_start(TestSetpoint("I1.50A_f3.00Hz", 1.5, 3.0, 0.0254))
    sink.on_block(SampleBlock(np.arange(100) / 1e3, np.zeros(100), np.full(100, 5.2e3),
                              lost_frames=3))
    sink.on_event(EventRecord(t_wall + 200, "trip", "force 5.2 kN above the 5 kN limit",
                              "I1.50A_f3.00Hz"))
    sink.on_test_end("I1.50A_f3.00Hz", False)
    sink.on_event(EventRecord(t_wall + 201, "campaign_end", "stopped after a trip"))
    sink.close()


def test_campaign_log_report_has_the_campaign_record(campaign: dict[str, Path]) -> None:
    root = campaign["root"]
    log = root / "run1.h5"
    _write_log(log, campaign["ident"], IDENT)
    out = root / "rep-log"
    assert rig("report", str(log), "--models", "bingham", "--out", str(out),
               "--timing-repeats", "1", "--quiet") == 0
    md = (out / "report.md").read_text()
    sec = md.split("## Campaign record", 1)[1].split("## Not drawn", 1)[0]
    assert 'name = "small-ident"' in sec and 'name = "simulated dyno"' in sec
    assert "[actuator.link]" in sec
    assert "9 complete test(s), 1 incomplete or discarded attempt(s)" in sec
    assert ("Lost frames: 5 in total (0 CRC errors). Interlock trips: 1. Faults: 0. "
            "Events: 11.") in sec
    ev = table(md, "Events and interlock trips")
    trip = [r for r in ev if r["kind"] == "TRIP trip"]
    assert len(trip) == 1 and trip[0]["message"] == "force 5.2 kN above the 5 kN limit"
    assert trip[0]["test"] == "I1.50A_f3.00Hz" and trip[0]["t [s]"] == "200.0"
    tests = {r["test"]: r for r in table(md, "Logged tests")}
    assert tests["I1.50A_f3.00Hz"]["status"] != "complete"
    assert tests["I1.50A_f3.00Hz"]["lost frames"] == "3"
    assert tests["I0.00A_f2.00Hz"]["lost frames"] == "2"  # the second test run
    assert all(24.0 < float(r["T mean [°C]"]) < 26.0 for n, r in tests.items()
               if n != "I1.50A_f3.00Hz")
    assert (out / "campaign_temperature.png").exists()
    ceq = {r["test"]: r["Ceq [N s/m]"] for r in table(md, "Tests:")}
    for name, r in tests.items():  # no on-line fits were logged; the report's own Ceq is shown
        assert r["on-line Ceq [N s/m]"] == "-"
        assert r["report Ceq [N s/m]"] == ceq.get(name, "-")
    meta = {r["key"]: r["value"] for r in table(md, "Campaign metadata")}
    assert meta == {"operator": "pytest"}
    # the log holds the same samples as the files: the same numbers
    full = {r["test"].split("_", 1)[1].removesuffix(".csv"): r
            for r in table((campaign["out"] / "report.md").read_text(), "Tests:")}
    rows = table(md, "Tests:")
    assert len(rows) == 9
    for r in rows:
        for col in ("Ceq [N s/m]", "K' [N/m]", "K'' [N/m]", "I [A]"):
            assert r[col] == full[r["test"]][col], (r["test"], col)
    assert "campaign record" not in md.split("## Not drawn", 1)[1]


# ----------------------------------------------------------------------------- user mistakes


def test_user_mistakes_get_one_line_and_nothing_is_overwritten(
    campaign: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    root = campaign["root"]
    out = campaign["out"]
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}

    def err(*args: str) -> str:
        capsys.readouterr()
        assert rig("report", *args, "--quiet") == 2
        e = capsys.readouterr().err
        assert e.count("\n") == 1 and "Traceback" not in e, e
        return e

    e = err(str(campaign["ident"]), "--out", str(out))
    assert "already holds" in e and "--force" in e
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == before
    e = err(str(root / "nope"), "--out", str(root / "x1"))
    assert "nope: no such file or folder" in e
    e = err(str(campaign["ident"]), "--out", str(root / "x2"), "--models", "magic")
    assert "unknown model 'magic'" in e
    e = err(str(campaign["ident"]), "--out", str(root / "x3"), "--currents", "0.2,a")
    assert "--currents: 'a' is not a number" in e
    e = err(str(campaign["ident"]), "--out", str(root / "x4"), "--frequency", "7")
    assert "no identification test near 7 Hz (tested: 1.50, 2.00, 2.50 Hz)" in e
    assert not (root / "x4").exists() or not any((root / "x4").iterdir())
    (root / "afile").write_text("x")
    e = err(str(campaign["ident"]), "--out", str(root / "afile"))
    assert "exists and is not a folder" in e


# ----------------------------------------------------------------------------- presentation


def test_measured_setpoints_are_printed_at_the_setpoints_resolution(
    campaign: dict[str, Path]
) -> None:
    """0.999999 Hz is 1.00 Hz and 3.67e-06 A is 0.00 A: no noise digits, no exponents."""
    md = (campaign["out"] / "report.md").read_text()
    tables = md_tables(md)
    seen = 0
    for _, (header, rows) in tables.items():
        for col in ("f [Hz]", "I [A]"):
            if col not in header:
                continue
            k = header.index(col)
            for r in rows:
                assert re.fullmatch(r"\d+\.\d\d", r[k]), (col, r[k])  # never -0.00 or 1e-05
                seen += 1
    assert seen >= 4 * 9
    from rig.report import fixed, setpoint_decimals

    assert setpoint_decimals([0.0, 0.2, 1.0]) == 2
    assert setpoint_decimals([1.0, 1.125, "x", float("nan")]) == 3
    assert setpoint_decimals([]) == 4 and setpoint_decimals([0.1234567]) == 4
    assert (fixed(0.999999, 2), fixed(3.67e-06, 2), fixed(-1.4e-4, 2)) == ("1.00", "0.00",
                                                                          "0.00")
    assert (fixed(2.5000149, 3), fixed(None, 2), fixed(float("nan"), 2)) == ("2.500", "-", "-")


def test_figure_titles_carry_the_papers_figure_numbers(tmp_path: Path) -> None:
    from rig import report as rp

    (tmp_path / "c.toml").write_text(IDENT.replace("[0.0, 0.5, 1.0]", "[0.0, 1.0]").replace(
        "[1.5, 2.0, 2.5]", "[2.0, 2.5]"))
    assert rig("sim", "record", str(tmp_path / "c.toml"), "--rate", "1000", "--out",
               str(tmp_path / "rec")) == 0
    data = rp.load_data(tmp_path / "rec")
    tests, _ = rp.analyse_data(data, ("bingham", "nvep"))
    series = rp.current_series(tests)
    ch = rp.choose_tests(tests, 2.0, None, rp.default_low_high, 2)
    figs = {
        "Fig. 2: Measured hysteresis cycles at 2.00 Hz": rp.figure_cycles(ch, "2"),
        "Fig. 3: Equivalent viscous damping vs current": rp.figure_ceq(series, "3"),
        "Fig. 4: Complex stiffness vs current": rp.figure_stiffness(series, "4"),
        "Fig. 9: Identified parameters: nonlinear viscoelastic-plastic (eqs 15-23)":
            rp.figure_parameters(series, "nvep", "9"),
        "Fig. 13: Nonlinear viscoelastic-plastic (eqs 15-23): reconstruction at 2.00 Hz":
            rp.figure_reconstruction(ch, "nvep", "13"),
        "Damper temperature over the campaign (recordings)":
            rp.figure_temperature(["a", "b"], [(25.0, 25.0, 25.0), (25.1, 25.0, 25.2)],
                                  "recordings"),
    }
    for title, fig in figs.items():
        assert fig.get_suptitle() == title
        assert all(ax.get_title() == "" for ax in fig.axes)  # no second, centred title


def test_no_temperature_figure_when_no_temperature_was_recorded(
    campaign: dict[str, Path]
) -> None:
    root = campaign["root"]
    src = root / "notemp"
    src.mkdir()
    for rec in read_recordings([campaign["ident"]])[:3]:
        meta = {k: v for k, v in rec.metadata.items()
                if k != "temperature_C" and not k.startswith("true_")}
        assert rec.I is not None
        write_recording(src / Path(rec.source).name, rec.t,
                        {"x_m": rec.x, "F_N": rec.F, "I_A": rec.I}, meta)
    out = root / "rep-notemp"
    assert rig("report", str(src), "--models", "bingham", "--out", str(out),
               "--timing-repeats", "1", "--quiet") == 0
    md = (out / "report.md").read_text()
    nd = {r["figure"]: r["reason"] for r in table(md, "Figures and tables the data did not allow")}
    assert "no T_C channel and no temperature_C metadata" in nd["temperatures"]
    assert not (out / "campaign_temperature.png").exists()
    assert all(r["T [°C]"] == "-" for r in table(md, "Tests:"))
