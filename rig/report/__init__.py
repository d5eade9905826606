"""The characterisation report: the paper's figures and tables from a campaign or recordings.

:func:`build_report` turns an identification set (a campaign log written by ``rig run``, a folder
of recording CSVs, or one recording) and optionally a validation set into a folder with PNG
figures, ``report.md``, ``report.html`` (the same content, linking the PNGs) and ``report.json``
(the numbers and the list of files). What it draws, after Snyder, Kamath and Wereley (2001):

========================  ==========================================================================
paper                     here
========================  ==========================================================================
Fig. 2                    measured F-x and F-v cycles for chosen currents at one frequency
Fig. 3, Fig. 4            Ceq, K' and K'' against current, one line per tested frequency
Figs. 8, 9                fitted hysteretic biviscous and NVEP parameters against current
Figs. 10-13               model reconstructions against the measured cycles for chosen tests
Figs. 14, 15              damping and force error per model, zero field and field apart, +- 1 sd
Figs. 16-19               validation: parameters interpolated over current x frequency, predicted
                          cycles against measured, prediction errors
Table 3                   the time per fit of every model, measured on this machine
-                         the campaign record of a log: configs, events, trips, lost frames,
                          temperatures
========================  ==========================================================================

The numbers are those of ``rig fit`` on the same data: the same pipeline
(:func:`rig.analysis.pipeline.analyse_recording`), the same parameter maps and predictions
(:mod:`rig.analysis.maps`). A figure that cannot be drawn (no validation set, currents unknown,
a single frequency, ...) is listed under "Not drawn" with the reason instead of being dropped.

Figures are drawn with matplotlib's object API on the Agg canvas (no pyplot, no display).

Modules
-------
:mod:`~rig.report.build` (:func:`build_report`: read, analyse, write, manifest),
:mod:`~rig.report.sections` (one function per section, each of one frozen
:class:`~rig.report.sections.ReportInput`, writing a :class:`~rig.report.sections.Page`),
:mod:`~rig.report.data` (inputs), :mod:`~rig.report.select` (which tests a figure shows),
:mod:`~rig.report.document` (Markdown/HTML and number formatting), :mod:`~rig.report.figures`,
:mod:`~rig.report.records` (non-periodic records, the F-v curve), :mod:`~rig.report.timing`
(Table 3), :mod:`~rig.report.constants`; the validation study is
:mod:`rig.analysis.validation`, shared with ``rig fit --validate``. A new section is a
function in ``sections.py`` added to ``SECTION_WRITERS`` (and its title to ``SECTIONS``).
"""

from rig.report.build import ReportResult, build_report, parse_currents, prepare_output
from rig.report.constants import SECTIONS
from rig.report.data import CampaignRecord, DataSet, analyse_data, load_data, validation_study
from rig.report.document import Document, fixed, setpoint_decimals
from rig.report.figures import (
    error_groups,
    figure_ceq,
    figure_cycles,
    figure_parameters,
    figure_reconstruction,
    figure_stiffness,
    figure_temperature,
)
from rig.report.select import choose_tests, current_series, default_low_high, frequency_groups
from rig.report.timing import time_fits

__all__ = [
    "SECTIONS",
    "CampaignRecord",
    "DataSet",
    "Document",
    "ReportResult",
    "analyse_data",
    "build_report",
    "choose_tests",
    "current_series",
    "default_low_high",
    "error_groups",
    "figure_ceq",
    "figure_cycles",
    "figure_parameters",
    "figure_reconstruction",
    "figure_stiffness",
    "figure_temperature",
    "fixed",
    "frequency_groups",
    "load_data",
    "parse_currents",
    "prepare_output",
    "setpoint_decimals",
    "time_fits",
    "validation_study",
]
