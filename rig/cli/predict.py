"""``rig predict MODEL.json RECORD... [--models ...] [--json OUT] [--report DIR]``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from rig.core.errors import InputError
from rig.core.files import write_text_atomic


def register(sub: Any) -> None:
    """Add ``rig predict``."""
    p: argparse.ArgumentParser = sub.add_parser(
        "predict", help="predict non-periodic records from parameters identified elsewhere",
        description="Predict records (random, chirp, earthquake) from a rig fit --json document: "
        "a sine campaign (parameters interpolated at the record's current and dominant "
        "frequency) or fitted records. Reports the force error (eq 27) and the correlation of "
        "measured and predicted force over the scored samples.",
    )
    p.add_argument("model", metavar="MODEL.json", help="a rig fit --json document")
    p.add_argument("records", nargs="+", metavar="RECORD", help="record CSV files or folders")
    p.add_argument("--models", default="all",
                   help="comma-separated models (as rig fit, plus spencer); default all")
    p.add_argument("--json", metavar="OUT", help="write the predictions as JSON")
    p.add_argument("--report", metavar="DIR",
                   help="write measured-vs-predicted force figures and predict.md into DIR")
    p.add_argument("--no-offset", action="store_true",
                   help="do not fit a constant force offset to each prediction")
    p.add_argument("--force", action="store_true", help="overwrite existing outputs")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Handler of ``rig predict``."""
    from rig.analysis.records import (
        load_records,
        predict_records,
        predictions_json,
        read_model_file,
    )
    from rig.cli.fit import parse_models
    from rig.cli.records import print_predictions
    from rig.core.files import json_safe

    models = parse_models(args.models)
    if args.json and Path(args.json).exists() and not args.force:
        raise InputError(f"{args.json}: already exists (use --force to overwrite)")
    if args.report and Path(args.report).exists() and any(Path(args.report).iterdir()) \
            and not args.force:
        raise InputError(f"{args.report}: folder is not empty (use --force to write into it)")
    doc = read_model_file(args.model)
    recs = load_records(args.records)
    preds, errors = predict_records(doc, recs, models, not args.no_offset)
    if not preds:
        why = errors[0]["error"] if errors else "no model of the document applies"
        raise InputError(f"{args.model}: no record could be predicted ({why})")
    out = predictions_json(preds, errors)
    out["records"] = [r.to_json() for r in recs]
    if args.report:
        from rig.report.records import write_prediction_report

        write_prediction_report(Path(args.report), recs, preds, args.model)
    if args.json:
        write_text_atomic(args.json, json.dumps(json_safe(out), indent=1) + "\n", args.force)
    print_predictions(preds, errors)
    return 0
