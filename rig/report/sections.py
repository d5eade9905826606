"""The report's sections: each a function of one frozen :class:`ReportInput`, writing a page."""

from __future__ import annotations

import json
import math
import statistics
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from matplotlib.figure import Figure

from rig.analysis.models import MODELS
from rig.analysis.pipeline import (
    ALL_MODELS,
    TestAnalysis,
)
from rig.analysis.validation import ValidationStudy
from rig.live import FAULT_KINDS, TRIP_KINDS  # the event kinds the live view marks as trips
from rig.report.constants import MODEL_FIGURE, NOISE_DAMPING_ERROR, SECTIONS
from rig.report.data import DataSet, LoggedTest, test_name
from rig.report.document import Document, fixed, mean_sd, ms, num, pct, setpoint_decimals, short
from rig.report.figures import (
    Writer,
    _label,
    error_groups,
    figure_ceq,
    figure_cycles,
    figure_errors,
    figure_interpolated,
    figure_parameters,
    figure_prediction,
    figure_reconstruction,
    figure_stiffness,
    figure_temperature,
)
from rig.report.select import (
    Series,
    choose_tests,
    condition_current,
    current_series,
    default_all,
    default_low_high,
    default_three,
    fmt_hz,
    frequency_groups,
)
from rig.report.timing import Timing, machine, time_fits


@dataclass(frozen=True)
class ReportInput:
    """Everything a section reads: the analysed tests, the options, and what follows from them."""

    data: DataSet
    tests: Sequence[TestAnalysis]
    skipped: Sequence[tuple[str, str]]
    study: ValidationStudy | None
    models: tuple[str, ...]
    f_req: float  # the frequency asked for (--frequency), else the paper's
    f_given: bool
    currents: tuple[float, ...] | None
    offset: bool
    repeats: int
    say: Callable[[str], None]
    series: Sequence[Series]
    n_known: int  # tests whose current is known
    choice_freq: float  # the tested frequency nearest f_req
    f_dec: int  # decimals of the frequency setpoints
    i_dec: int  # decimals of the current setpoints

    @classmethod
    def of(
        cls, data: DataSet, tests: Sequence[TestAnalysis], skipped: Sequence[tuple[str, str]],
        study: ValidationStudy | None, models: tuple[str, ...], frequency_hz: float,
        frequency_given: bool, currents: tuple[float, ...] | None, offset: bool, repeats: int,
        say: Callable[[str], None],
    ) -> ReportInput:
        """The input of the sections, with the series, frequency and resolutions worked out."""
        # measured frequency and current are printed to the resolution of the nominal
        # setpoints (0.999999 Hz is 1.00 Hz, 3.67e-06 A is 0.00 A): the rest is noise
        every = [*tests, *(study.tests if study is not None else ())]
        return cls(
            data, tuple(tests), tuple(skipped), study, models, frequency_hz, frequency_given,
            currents, offset, repeats, say, series=tuple(current_series(tests)),
            n_known=sum(condition_current(t) is not None for t in tests),
            choice_freq=min((g for g, _ in frequency_groups(tests)),
                            key=lambda g: abs(math.log(g / frequency_hz))),
            f_dec=setpoint_decimals([t.metadata.get("frequency_Hz") for t in every]),
            i_dec=setpoint_decimals([t.metadata.get("current_A") for t in every], hi=3),
        )

    def f_txt(self, f: float | None) -> str:
        """A measured frequency [Hz] at the setpoints' resolution."""
        return fixed(f, self.f_dec)

    def i_txt(self, i: float | None) -> str:
        """A measured current [A] at the setpoints' resolution."""
        return fixed(i, self.i_dec)


@dataclass
class Page:
    """What the sections write: the document, the figure files, and the numbers for the manifest."""

    doc: Document
    writer: Writer
    timings: list[Timing] = field(default_factory=list)  # Table 3
    records_json: dict[str, Any] | None = None  # non-periodic validation records

    def save(self, fig: Figure, name: str, caption: str) -> None:
        """Write the figure and put it in the document."""
        self.doc.figure(self.writer.save(fig, name), caption)


def summary(r: ReportInput, page: Page) -> None:
    """The tests analysed and skipped, the models, where the numbers come from."""
    d = page.doc
    d.section(SECTIONS[0])
    what = ("a campaign log" if r.data.kind == "log" else
            "a folder of recordings" if Path(r.data.path).is_dir() else "a recording")
    d.para(f"Identification set: `{r.data.path}` ({what}): {len(r.tests)} sinusoidal "
           f"test(s) analysed, {len(r.skipped)} file(s) or test(s) skipped.")
    if r.study is not None:
        d.para(f"Validation set: `{r.study.path}`: {len(r.study.tests)} sinusoidal "
               f"test(s), {len(r.study.skipped)} skipped.")
    d.para(f"Models: {', '.join(MODELS[m].title for m in r.models)}. Force offset "
           f"{'fitted as a nuisance parameter' if r.offset else 'not fitted'}. "
           f"Frequency of the cycle figures and Table 3: {fmt_hz(r.choice_freq)} Hz "
           + ("(--frequency)." if r.f_given else
              "(the tested frequency nearest the paper's 2.00 Hz; choose with --frequency)."))
    srcs = {t.current_source for t in r.tests}
    if "unknown" in srcs:
        d.para(f"The current is unknown for {sum(t.current_a is None for t in r.tests)} "
               "test(s) (no I_A channel and no current_A metadata).")
    d.para(f"Made by rig {_rig_version()} on {time.strftime('%Y-%m-%d %H:%M:%S %Z')}.")
    rows = []
    for t in r.tests:
        lin = t.linear
        rows.append((test_name(t), r.f_txt(t.frequency_hz), r.i_txt(t.current_a),
                     num(1e3 * t.amplitude_m, 5), str(len(t.cycles)), num(t.temperature_c, 4),
                     num(lin.energy_J), num(lin.Ceq_Ns_m), num(lin.Kstorage_N_m),
                     num(lin.Kloss_N_m)))
    d.table(("test", "f [Hz]", "I [A]", "X0 [mm]", "cycles", "T [°C]", "E [J]",
             "Ceq [N s/m]", "K' [N/m]", "K'' [N/m]"), rows,
            "Tests: measured frequency, current and amplitude; energy per cycle (eq 2), Ceq "
            "(eq 3), K' and K'' (eq 7) over the steady cycles")
    if r.skipped:
        d.table(("skipped", "reason"), [(Path(s).name, why) for s, why in r.skipped],
                "Files or tests that are not sinusoidal tests")


def cycles(r: ReportInput, page: Page) -> None:
    """Fig. 2: measured cycles at the chosen frequency, and the F-v curve."""
    d = page.doc
    d.section(SECTIONS[1])
    ch = choose_tests(r.tests, r.f_req, r.currents, default_all, 4)
    for n in ch.notes:
        d.para(n)
    if not ch.tests:
        d.missing("Fig. 2", f"none of the requested currents was tested at "
                  f"{fmt_hz(ch.frequency_hz)} Hz")
        from rig.report.records import add_force_velocity

        add_force_velocity(r, page)  # issue 14: the F-v curve
        return
    page.save(figure_cycles(ch, "2"), "fig02_cycles.png",
               f"Fig. 2: measured hysteresis cycles (middle steady cycle) at "
               f"{fmt_hz(ch.frequency_hz)} Hz for "
               + ", ".join(_label(t) for t in ch.tests) + ".")
    from rig.report.records import add_force_velocity

    add_force_velocity(r, page)  # issue 14: the F-v curve


def _need_currents(r: ReportInput, page: Page, what: str) -> bool:
    if r.series:
        return True
    page.doc.missing(what, f"the current is unknown for all {len(r.tests)} tests (no I_A "
                           "channel and no current_A metadata), so nothing can be drawn "
                           "against current")
    return False


def _left_out(r: ReportInput, page: Page) -> None:
    n = len(r.tests) - r.n_known
    if n and r.series:
        page.doc.para(f"{n} test(s) with an unknown current are left out of the figures "
                      "against current.")


def ceq(r: ReportInput, page: Page) -> None:
    """Fig. 3: Ceq against current, one line per frequency."""
    page.doc.section(SECTIONS[2])
    if not _need_currents(r, page, "Fig. 3"):
        return
    _left_out(r, page)
    if len(r.series) == 1:
        page.doc.para("A single frequency was tested, so Fig. 3 has one line.")
    page.save(figure_ceq(r.series, "3"), "fig03_ceq.png",
               "Fig. 3: equivalent viscous damping Ceq = E / (pi Omega X0^2) vs applied "
               "current, one line per tested frequency (numbers in the Summary table).")


def stiffness(r: ReportInput, page: Page) -> None:
    """Fig. 4: K' and K'' against current, one line per frequency."""
    page.doc.section(SECTIONS[3])
    if not _need_currents(r, page, "Fig. 4"):
        return
    _left_out(r, page)
    page.save(figure_stiffness(r.series, "4"), "fig04_stiffness.png",
               "Fig. 4: storage stiffness K' and loss stiffness K'' (eq 7) vs applied "
               "current, one line per tested frequency.")


def parameters(r: ReportInput, page: Page) -> None:
    """Figs. 8, 9 and a table of the identified parameters of every model."""
    d = page.doc
    d.section(SECTIONS[4])
    for model, fig_no in (("hysteretic_biviscous", "Fig. 8"), ("nvep", "Fig. 9")):
        if model not in r.models:
            d.missing(fig_no, f"model '{model}' not selected (--models)")
        elif _need_currents(r, page, fig_no):
            bad = sum(not t.fits[model].converged for t in r.tests)
            page.save(figure_parameters(r.series, model, fig_no.removeprefix("Fig. ")),
                       f"fig{fig_no[-1]:0>2}_{model}_parameters.png",
                       f"{fig_no}: identified {MODELS[model].title} parameters vs current, "
                       "one line per tested frequency"
                       + (f"; x marks the {bad} fit(s) that did not converge." if bad
                          else "."))
    for model in r.models:
        spec = MODELS[model]
        rows = []
        for t in r.tests:
            fit = t.fits[model]
            rows.append((test_name(t), r.f_txt(t.frequency_hz), r.i_txt(t.current_a),
                         *(num(fit.params[p], 6) for p in spec.params), num(fit.offset_N, 6),
                         pct(fit.force_error), pct(fit.damping_error),
                         "yes" if fit.converged else "no"))
        d.table(("test", "f [Hz]", "I [A]",
                 *(f"{p} [{spec.units[p]}]" for p in spec.params), "offset [N]",
                 "force error [%]", "damping error [%]", "converged"), rows,
                f"Identified parameters, {spec.title} (SI units)")


def reconstructions(r: ReportInput, page: Page) -> None:
    """Figs. 10-13: each model's reconstruction of chosen measured cycles."""
    d = page.doc
    d.section(SECTIONS[5])
    ch = choose_tests(r.tests, r.f_req, r.currents, default_low_high, 2)
    for n in ch.notes:
        d.para(n)
    for model in r.models:
        fig_no = f"Fig. {MODEL_FIGURE[model]}"
        if not ch.tests:
            d.missing(fig_no, "none of the requested currents was tested at "
                      f"{fmt_hz(ch.frequency_hz)} Hz")
            continue
        page.save(figure_reconstruction(ch, model, MODEL_FIGURE[model]),
                   f"fig{MODEL_FIGURE[model]:0>2}_{model}_reconstruction.png",
                   f"{fig_no}: {MODELS[model].title} reconstructions (lines) with the "
                   f"measured middle steady cycle (circles), {fmt_hz(ch.frequency_hz)} Hz, "
                   + ", ".join(_label(t) for t in ch.tests) + ".")
    for m in ALL_MODELS:
        if m not in r.models and m != "bouc_wen":
            d.missing(f"Fig. {MODEL_FIGURE[m]}", f"model '{m}' not selected (--models)")


def _error_section(
    r: ReportInput, page: Page, items: Sequence[tuple[TestAnalysis, Mapping[str, float]]],
    dmg: Sequence[tuple[TestAnalysis, Mapping[str, float]]], models: Sequence[str],
    figs: tuple[str, str], names: tuple[str, str], label: str,
) -> None:
    d = page.doc
    for vals, fig_no, fname, what in ((dmg, figs[0], names[0], "damping error"),
                                      (items, figs[1], names[1], "force error")):
        g = error_groups(vals, models)
        top = max((abs(v) for _, e in vals for v in e.values() if math.isfinite(v)),
                  default=math.nan)
        if what == "damping error" and top < NOISE_DAMPING_ERROR:
            d.missing(fig_no, f"every {label.lower()} damping error is below "
                      f"{100 * NOISE_DAMPING_ERROR:g} % (largest {100 * top:.2g} %): a "
                      "converged least-squares fit reproduces the measured dissipated "
                      "energy, so bars would only show numerical noise; the values are in "
                      "the tables")
            continue
        page.save(figure_errors(g, models, what, f"{fig_no}: {label} {what}"), fname,
                   f"{fig_no}: mean {what} per model on the {label.lower()} set, zero "
                   "field and applied field apart, whiskers one standard deviation.")
        if not g.n_zero and not g.n_field:
            d.missing(f"{fig_no}a, {fig_no}b", "zero field and applied field cannot be told "
                      f"apart: the current is unknown for all {g.n_unknown} tests (their "
                      "errors are shown together as 'current unknown')")
        elif not g.n_zero:
            d.missing(f"{fig_no}a", f"no zero-field test (I = 0) in the {label.lower()} set")
        elif not g.n_field:
            d.missing(f"{fig_no}b", f"no test with an applied field in the {label.lower()} "
                      "set" + (" whose current is known" if g.n_unknown else ""))
    rows = []
    for what, vals in (("force error", items), ("damping error", dmg)):
        g = error_groups(vals, models)
        groups: list[tuple[str, int, dict[str, list[float]]]] = []
        if g.n_zero:
            groups.append(("zero field (I = 0)", g.n_zero, g.zero))
        if g.n_field:
            groups.append(("field (I > 0)", g.n_field,
                           {m: g.field_all(m) for m in models}))
            for c, per in g.field.items():
                groups.append((f"I = {c:.2f} A", g.field_counts[c], per))
        if g.n_unknown:
            groups.append(("current unknown", g.n_unknown, g.unknown))
        for gname, n, per_model in groups:
            cells = []
            for m in models:
                mu, sd = mean_sd(per_model[m])
                cells.append(f"{pct(mu)} ({pct(sd)})")
            rows.append((f"{gname}, {what}", str(n), *cells))
    d.table(("tests", "n", *(short(m) for m in models)), rows,
            f"{label} errors per model: mean (sd) in %, eq (27) force error and "
            "equivalent-damping error")


def errors(r: ReportInput, page: Page) -> None:
    """Figs. 14, 15: force and damping error per model on the identification set."""
    d = page.doc
    d.section(SECTIONS[6])
    force = [(t, {m: t.fits[m].force_error for m in r.models}) for t in r.tests]
    damp = [(t, {m: t.fits[m].damping_error for m in r.models}) for t in r.tests]
    _error_section(r, page, force, damp, r.models, ("Fig. 14", "Fig. 15"),
                        ("fig14_damping_error.png", "fig15_force_error.png"),
                        "Identification")
    rows = [(test_name(t), r.f_txt(t.frequency_hz), r.i_txt(t.current_a),
             *(pct(t.fits[m].force_error) for m in r.models)) for t in r.tests]
    d.table(("test", "f [Hz]", "I [A]", *(f"{short(m)} [%]" for m in r.models)),
            rows, "Force error of eq (27) per test and model")


def table3(r: ReportInput, page: Page) -> None:
    """Table 3: the time per fit of every model at the chosen frequency."""
    d = page.doc
    d.section(SECTIONS[7])
    ch = choose_tests(r.tests, r.f_req, r.currents, default_three, 3)
    if not ch.tests:
        d.missing("Table 3", "none of the requested currents was tested at "
                  f"{fmt_hz(ch.frequency_hz)} Hz")
        return
    r.say("timing the fits (Table 3)")
    page.timings = time_fits(ch.tests, r.models, r.offset, r.repeats)
    hdr = ["model"] + [f"{_label(t)} [ms]" for t in ch.tests] + [
        "evaluations", f"all {len(r.tests)} tests: median (max) [ms]", "vs hyst. biviscous"]
    base = {t.test: t.wall_s for t in page.timings if t.model == "hysteretic_biviscous"}
    rows = []
    for m in r.models:
        tm = [t for t in page.timings if t.model == m]
        alltimes = [t.fits[m].time_s for t in r.tests]
        ratio = [t.wall_s / base[t.test] for t in tm if base.get(t.test)]
        rows.append((short(m),
                     *(f"{ms(t.wall_s)} (cpu {ms(t.cpu_s)})" for t in tm),
                     " / ".join(str(t.nfev) for t in tm),
                     f"{ms(statistics.median(alltimes))} ({ms(max(alltimes))})",
                     f"{ms(statistics.fmean(ratio) / 1e3)}x" if ratio else "-"))
    d.table(hdr, rows, f"Table 3: time per fit at {fmt_hz(ch.frequency_hz)} Hz, best of "
            f"{max(1, r.repeats)} run(s), wall (CPU) in ms; evaluations = model "
            "evaluations of the final fit")
    d.para(f"Measured on this machine: {machine()}. Samples per fit: "
           + ", ".join(f"{short(t.model)} {t.n_samples}"
                       for t in page.timings[:len(r.models)])
           + ". NVEP and Bouc-Wen start from the test's hysteretic biviscous fit, whose time "
           "is not included; Bouc-Wen is fitted to the middle steady cycle only. The 'all "
           "tests' column is the single timed run of the report's own fits (it includes "
           "one-off start-up costs).")
    if not all(t.same_result for t in page.timings):
        d.para("**Warning:** a timed re-fit did not reproduce the report's parameters.")
    for n in ch.notes:
        d.para(n)


def validation(r: ReportInput, page: Page) -> None:
    """Figs. 16-19: the validation set predicted from interpolated parameters."""
    d = page.doc
    d.section(SECTIONS[8])
    st = r.study
    figs = ("Figs. 16-17 (predicted cycles)", "Figs. 18-19 (prediction errors)",
            "interpolated parameters")
    from rig.report.records import add_record_predictions

    add_record_predictions(r, page)  # issue 14: non-periodic validation records
    if st is None:
        for f in figs:
            d.missing(f, "no validation set given (--validate PATH)")
        return
    if not st.tests:
        reason = (f"none of the {len(st.skipped)} file(s) of {st.path} is a sinusoidal test"
                  + (f" ({Path(st.skipped[0][0]).name}: {st.skipped[0][1]})"
                     if st.skipped else ""))
        for f in figs:
            d.missing(f, reason)
        return
    d.para(f"The identification parameters are interpolated linearly over current x "
           f"frequency (a Delaunay triangulation, as MATLAB's 2-D interpolation in the "
           f"paper) to each validation test's measured current and frequency; the "
           f"predicted force is re-tared to the measured mean. {len(st.tests)} "
           f"validation test(s).")
    for m, err in st.map_errors.items():
        if m == "bouc_wen":
            d.para(f"Bouc-Wen is not validated: {err}.")
        else:
            d.missing(f"validation of {short(m)}", err)
    predicted = [m for m in r.models if st.predictions.get(m)]
    for m in r.models:
        if m in st.failures and st.failures[m] and not st.predictions.get(m):
            d.missing(f"validation of {short(m)}",
                      f"no validation test could be predicted ({st.failures[m][0][1]})")
    if not predicted:
        return
    fails = {s for m in predicted for s, _ in st.failures[m]}
    if fails:
        d.para(f"{len(fails)} validation test(s) could not be predicted: "
               + "; ".join(sorted({why for m in predicted for _, why in st.failures[m]}))[:600])
    # interpolated parameters
    for m in ("hysteretic_biviscous", "nvep"):
        if m in predicted:
            page.save(figure_interpolated(m, st.maps[m], r.series, st.predictions[m]),
                       f"fig16p_{m}_interpolated.png",
                       f"Parameters of the {MODELS[m].title} model identified (lines, by "
                       "frequency) and interpolated to the validation conditions "
                       "(diamonds).")
    # predicted cycles
    pred_tests = [t for t in st.tests if all(
        any(p.source == t.source for p in st.predictions[m]) for m in predicted)]
    vf = r.f_req if r.f_given else r.choice_freq
    ch = (choose_tests(pred_tests, vf, r.currents, default_three, 3) if pred_tests
          else None)
    for m, no in (("hysteretic_biviscous", "16"), ("nvep", "17")):
        if m not in predicted:
            if m not in r.models:
                d.missing(f"Fig. {no}", f"model '{m}' not selected (--models)")
            continue
        if ch is None or not ch.tests:
            d.missing(f"Fig. {no}", "no predicted validation test at the chosen currents")
            continue
        by_src = {p.source: p for p in st.predictions[m]}
        page.save(figure_prediction(m, ch, by_src, ch.frequency_hz, no),
                   f"fig{no}_{m}_prediction.png",
                   f"Fig. {no}: {MODELS[m].title} cycles predicted from interpolated "
                   f"parameters (lines) and measured (circles), {fmt_hz(ch.frequency_hz)} "
                   "Hz, " + ", ".join(_label(t) for t in ch.tests) + ".")
    if ch is not None:
        for n in ch.notes:
            d.para(n)
    # errors
    by = {t.source: t for t in st.tests}
    force: dict[str, dict[str, float]] = {}
    damp: dict[str, dict[str, float]] = {}
    for m in predicted:
        for p in st.predictions[m]:
            force.setdefault(p.source, {})[m] = p.force_error
            damp.setdefault(p.source, {})[m] = p.damping_error
    _error_section(r, page, [(by[s], v) for s, v in force.items()],
                        [(by[s], v) for s, v in damp.items()], predicted,
                        ("Fig. 18", "Fig. 19"),
                        ("fig18_prediction_damping_error.png",
                         "fig19_prediction_force_error.png"), "Validation")
    rows = []
    for t in st.tests:
        if t.source not in force:
            continue
        rows.append((test_name(t), r.f_txt(t.frequency_hz), r.i_txt(t.current_a),
                     num(t.linear.Ceq_Ns_m),
                     *(pct(force[t.source].get(m)) for m in predicted),
                     *(pct(damp[t.source].get(m)) for m in predicted)))
    d.table(("test", "f [Hz]", "I [A]", "Ceq [N s/m]",
             *(f"{short(m)} force error [%]" for m in predicted),
             *(f"{short(m)} damping error [%]" for m in predicted)), rows,
            "Prediction errors per validation test")
    for m in predicted:
        spec = MODELS[m]
        d.table(("test", "f [Hz]", "I [A]", *(f"{p} [{spec.units[p]}]" for p in spec.params)),
                [(test_name(by[p.source]), r.f_txt(p.frequency_hz),
                  r.i_txt(p.current_a), *(num(p.params[k]) for k in spec.params))
                 for p in st.predictions[m]],
                f"Interpolated parameters, {spec.title}")


def validation_json(r: ReportInput) -> dict[str, Any] | None:
    """The validation numbers in the shape of ``rig fit --json``'s ``validation``."""
    st = r.study
    if st is None:
        return None
    out: dict[str, Any] = {}
    for m in r.models:
        if m in st.map_errors:
            out[m] = {"error": st.map_errors[m]}
            continue
        preds = st.predictions.get(m, [])
        ok = [p.force_error for p in preds]
        out[m] = {"tests": [p.to_json() for p in preds]
                  + [{"source": s, "error": why} for s, why in st.failures.get(m, [])],
                  "mean_force_error": sum(ok) / len(ok) if ok else None}
    return out


def campaign(r: ReportInput, page: Page) -> None:
    """The campaign record of a log (configs, events, trips), or the recordings' temperatures."""
    d = page.doc
    d.section(SECTIONS[9])
    rec = r.data.record
    if rec is None:
        d.missing("campaign record", f"{r.data.path} is recordings, not a campaign log: "
                  "no rig or campaign config, events, interlock trips or lost-frame counts "
                  "were recorded with them")
        temps = [None if t.temperature_c is None else
                 (t.temperature_c, t.temperature_c, t.temperature_c) for t in r.tests]
        if any(x is not None for x in temps):
            page.save(figure_temperature([test_name(t) for t in r.tests], temps,
                                          "recordings"), "campaign_temperature.png",
                       "Mean damper temperature of each recording, in the order analysed.")
            d.table(("test", "T mean [°C]"), [(test_name(t), num(t.temperature_c, 5))
                                              for t in r.tests if t.temperature_c
                                              is not None], "Temperatures")
        else:
            d.missing("temperatures", "the recordings hold no temperature (no T_C channel "
                      "and no temperature_C metadata)")
        return
    cfg = rec.config
    d.para(f"Campaign log `{rec.path}`, created {cfg.created_utc} by rig {cfg.rig_version}; "
           f"{len(rec.tests)} complete test(s), {len(rec.incomplete)} incomplete or discarded "
           "attempt(s).")
    if cfg.meta:
        text = {str(k): v if isinstance(v, str) else json.dumps(v) for k, v in cfg.meta.items()}
        long = {k for k, v in text.items() if len(v) > 100}
        d.table(("key", "value"), [(k, "(below)" if k in long else v)
                                   for k, v in text.items()], "Campaign metadata")
        for k in sorted(long):
            v = cfg.meta[k]
            d.para(f"**{k}**")
            d.pre(json.dumps(v, indent=1) if not isinstance(v, str) else v)
    d.heading("Campaign config")
    if cfg.campaign_config.strip():
        d.pre(cfg.campaign_config)
    else:
        d.missing("campaign config", "the log holds no campaign config text")
    d.heading("Rig config")
    if cfg.rig_config.strip():
        d.pre(cfg.rig_config)
    else:
        d.missing("rig config", "the log holds no rig config text")
    d.heading("Tests")
    all_tests = [*rec.tests, *rec.incomplete]

    def temp_cells(lt: LoggedTest) -> tuple[str, str, str]:
        if lt.temperature_c is None:
            return ("-", "-", "-")
        return tuple(num(v, 4) for v in lt.temperature_c)  # type: ignore[return-value]

    offline = {t.source.rsplit(":", 1)[-1]: t.linear.Ceq_Ns_m for t in r.tests}
    d.table(("test", "status", "attempt", "I set [A]", "f set [Hz]", "X set [mm]",
             "samples", "cycles", "fits", "events", "lost frames", "CRC errors",
             "T mean [°C]", "T min [°C]", "T max [°C]", "on-line Ceq [N s/m]",
             "report Ceq [N s/m]"),
            [(lt.test_id, lt.status, str(lt.attempt), num(lt.current_a), num(lt.frequency_hz),
              num(1e3 * lt.amplitude_m, 5), str(lt.n_samples), str(lt.n_cycles),
              str(lt.n_fits), str(lt.n_events), str(lt.lost_frames), str(lt.crc_errors),
              *temp_cells(lt), num(lt.online_ceq), num(offline.get(lt.test_id)))
             for lt in all_tests],
            "Logged tests (complete first, then incomplete attempts); on-line Ceq is the "
            "mean of the per-cycle fits the campaign logged, report Ceq the report's own")
    lost = sum(lt.lost_frames for lt in all_tests)
    crc = sum(lt.crc_errors for lt in all_tests)
    trips = [e for e in rec.events if e.kind in TRIP_KINDS]
    faults = [e for e in rec.events if e.kind in FAULT_KINDS]
    d.para(f"Lost frames: {lost} in total ({crc} CRC errors). Interlock trips: {len(trips)}. "
           f"Faults: {len(faults)}. Events: {len(rec.events)}.")
    d.heading("Events")
    if rec.events:
        t0 = rec.events[0].t_wall
        d.table(("t [s]", "kind", "test", "message"),
                [(f"{e.t_wall - t0:.1f}", ("TRIP " if e.kind in TRIP_KINDS else "") + e.kind,
                  e.test_id or "-", e.message) for e in rec.events],
                "Events and interlock trips (time from the first event)")
    else:
        d.para("No events were logged.")
    temps = [lt.temperature_c for lt in all_tests]
    if any(x is not None for x in temps):
        page.save(figure_temperature([lt.test_id for lt in all_tests], temps, "log"),
                   "campaign_temperature.png",
                   "Damper temperature of each logged test (mean, min-max bars), complete "
                   "tests in run order then incomplete attempts.")
    else:
        d.missing("temperatures", "the log holds no temperature channel (T_C)")


def not_drawn(r: ReportInput, page: Page) -> None:
    """Every figure or table the data did not allow, with the reason."""
    d = page.doc
    d.section(SECTIONS[10])
    items = list(d.not_drawn)
    if not items:
        d.para("Every figure was drawn.")
        return
    d.table(("section", "figure", "reason"), [(n.section, n.what, n.reason) for n in items],
            "Figures and tables the data did not allow")


#: Every section in order: each writes its part of the page from the input alone.
SECTION_WRITERS: tuple[Callable[[ReportInput, Page], None], ...] = (
    summary, cycles, ceq, stiffness, parameters, reconstructions, errors, table3, validation,
    campaign, not_drawn,
)


def write_sections(r: ReportInput, page: Page) -> None:
    """Write every section of the report into ``page``."""
    for section in SECTION_WRITERS:
        section(r, page)


def _rig_version() -> str:
    import rig

    return str(getattr(rig, "__version__", "?"))


