"""The validation study of section XI: a validation set predicted from interpolated parameters.

The identification set's parameters of every model are mapped over current x frequency
(:class:`rig.analysis.maps.ParameterMap`) and evaluated at each validation test's measured
current and frequency. ``rig fit --validate`` and ``rig report --validate`` both run this one
study and only format it differently.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from rig.analysis.maps import ParameterMap, Prediction, predict_test
from rig.analysis.pipeline import TestAnalysis
from rig.core.errors import AnalysisError

#: why Bouc-Wen is not validated (its per-test parameters are not smooth enough to interpolate)
BOUC_WEN_NOT_INTERPOLATED = ("per-test Bouc-Wen parameters are not smooth enough in current and "
                             "frequency to interpolate (as rig fit)")


@dataclass
class ValidationStudy:
    """Every validation test predicted with every interpolable model.

    ``outcomes[model]`` lists, in the order of ``tests``, each test's :class:`Prediction` or its
    ``(source, reason)``; ``predictions`` and ``failures`` are the two kinds apart.
    """

    tests: list[TestAnalysis]
    path: str = ""  # where the validation set came from
    skipped: list[tuple[str, str]] = field(default_factory=list)  # (source, why) not a sine test
    maps: dict[str, ParameterMap] = field(default_factory=dict)
    map_errors: dict[str, str] = field(default_factory=dict)
    outcomes: dict[str, list[Prediction | tuple[str, str]]] = field(default_factory=dict)

    @property
    def predictions(self) -> dict[str, list[Prediction]]:
        """The tests each model predicted."""
        return {m: [o for o in out if isinstance(o, Prediction)]
                for m, out in self.outcomes.items()}

    @property
    def failures(self) -> dict[str, list[tuple[str, str]]]:
        """The (source, reason) of the tests each model could not predict."""
        return {m: [o for o in out if not isinstance(o, Prediction)]
                for m, out in self.outcomes.items()}

    def fit_json(self, models: Sequence[str]) -> dict[str, Any]:
        """The ``validation`` of ``rig fit --json``: per model the tests in order, the mean error.

        A model without a map says why (``{"error": ...}``); Bouc-Wen and Spencer's model, which
        are not interpolated, are left out.
        """
        out: dict[str, Any] = {}
        for model in models:
            if model in ("bouc_wen", "spencer"):
                continue
            if model in self.map_errors:
                out[model] = {"error": self.map_errors[model]}
                continue
            tests: list[dict[str, Any]] = [
                o.to_json() if isinstance(o, Prediction) else {"source": o[0], "error": o[1]}
                for o in self.outcomes.get(model, [])]
            ok = [t["force_error"] for t in tests if "force_error" in t]
            out[model] = {"tests": tests, "mean_force_error": sum(ok) / len(ok) if ok else None}
        return out


def validation_study(
    ident: Sequence[TestAnalysis], tests: Sequence[TestAnalysis], models: Sequence[str],
    path: str = "", skipped: Sequence[tuple[str, str]] = (),
) -> ValidationStudy:
    """Predict every validation test (prepared) from the identification tests (fitted)."""
    study = ValidationStudy(list(tests), path, list(skipped))
    for model in models:
        if model == "bouc_wen":
            study.map_errors[model] = BOUC_WEN_NOT_INTERPOLATED
            continue
        try:
            pmap = ParameterMap.from_tests(ident, model)
        except AnalysisError as err:
            study.map_errors[model] = str(err)
            continue
        study.maps[model] = pmap
        outcomes: list[Prediction | tuple[str, str]] = []
        for t in tests:
            try:
                outcomes.append(predict_test(pmap, t))
            except AnalysisError as err:  # also a degenerate set of points (rig.analysis.maps)
                outcomes.append((t.source, str(err)))
        study.outcomes[model] = outcomes
    return study
