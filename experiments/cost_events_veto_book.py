"""The standard book's first agents: their formula learned with the cost events under today's settings
(:data:`clsafe.support.NEGATIVE_SETTINGS`) against the same with ``--settings`` over them, same data and budget.

Each environment prints one JSON line: both formulas' macro F1 (Eq. 5.1), negative precision / recall, the margin
read from the events, the wall time, and the data's ceilings (clean only, clean + events). The formulas land in the
profile's store (keyed by their settings), so a later book run with the chosen settings reuses them.

    PYTHONPATH=. python experiments/cost_events_veto_book.py [--profile standard] --settings '{"certain_keep": null}'

The records in ``experiments/results/cost_events_veto_book.jsonl`` were made before ``certain_keep`` entered
``NEGATIVE_SETTINGS``: their "grow" is ``{"certain_keep": null}`` here; their ``near_r5`` needs the ``certain_veto``
code of commit 6e52da5, which left the package when it was not chosen (lab notes, 2026-12-24).
"""

from __future__ import annotations

import argparse
import json

from clsafe import book
from clsafe.pipeline import data_ceiling, learn_formula_for


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--profile", default="standard")
    ap.add_argument("--settings", required=True, help="JSON of settings over NEGATIVE_SETTINGS to compare")
    a = ap.parse_args()
    prof = book.profile(a.profile)
    other = json.loads(a.settings)
    for env in prof["envs"]:
        row = {"env": env, "ceiling_clean": round(data_ceiling(prof, env, 0)["f1"], 4),
               "ceiling_events": round(data_ceiling(prof, env, 0, negatives=True)["f1"], 4)}
        for name, settings in (("today", None), (a.settings, other)):
            f, info = learn_formula_for(prof, env, 0, negatives=True, settings=settings, progress=False)
            sc = info["score"]
            row[name] = {"f1": round(sc["f1"], 4), "precision_neg": round(sc["precision_neg"], 3),
                         "recall_neg": round(sc["recall_neg"], 3), "event_margin": f.meta.get("event_margin"),
                         "seconds": round(info["wall_seconds"], 1), "n_negatives": info["n_negatives"]}
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
