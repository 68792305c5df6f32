"""statrack eval's per-sequence tables: one row per sequence, one cell per tracker, the figures
those of report.json."""

import csv

from training.report import write_sequence_tables


def _seq(precision, auc):
    return {"precision": precision, "auc": auc, "norm_precision": precision / 2, "frames_scored": 100}


REPORT = {"benchmark": "sot-train", "trackers": {
    "weak": {"auc": 0.2, "precision": 0.5, "norm_precision": 0.2, "fps": 30.0, "energy_mj": float("nan"),
             "sequences": {"boat": _seq(0.35, 0.238), "car": _seq(1.0, 0.79)}},
    "strong": {"auc": 0.7, "precision": 1.0, "norm_precision": 0.5, "fps": 30.0, "energy_mj": float("nan"),
               "sequences": {"boat": _seq(0.99, 0.43)}},
}}


def test_per_sequence_tables_hold_each_trackers_figures(tmp_path):
    write_sequence_tables(REPORT, tmp_path)
    md = (tmp_path / "sequences.md").read_text().splitlines()
    assert md[0] == "| Sequence | strong Prec. / Succ. | weak Prec. / Succ. |"  # best AUC first, as table.md
    assert md[2] == "| boat | 99.0 / 43.0 | 35.0 / 23.8 |"
    assert md[3] == "| car | - | 100.0 / 79.0 |"  # a sequence one tracker has no result for
    with open(tmp_path / "sequences.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["sequence"], r["tracker"]) for r in rows] == [("boat", "strong"), ("boat", "weak"), ("car", "weak")]
    assert rows[1] == {"benchmark": "sot-train", "sequence": "boat", "tracker": "weak", "prec": "35.0",
                       "succ": "23.8", "norm_prec": "17.5", "frames_scored": "100"}
