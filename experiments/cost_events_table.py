"""Markdown tables of ``experiments/cost_events.py``'s records: macro F1 per case and variant, with both ceilings.

    python experiments/cost_events_table.py experiments/results/cost_events.jsonl [VARIANT ...]

Rows of the same case (preset, layout seed, margin, depth) are merged; a variant run twice keeps its last record.
Also reads ``experiments/cost_events_agent_layouts.py``'s records (an agent's data: no margin or depth). The last
row is each variant's mean F1 over the cases it ran on (and how many).
"""

from __future__ import annotations

import json
import sys


def main() -> None:
    path, wanted = sys.argv[1], sys.argv[2:]
    cases: dict[tuple, dict] = {}
    for line in open(path):
        r = json.loads(line)
        key = (r["preset"], r["layout_seed"], r.get("margin"), r.get("depth"))
        c = cases.setdefault(key, {"n_clean": r["n_clean"], "n_events": r["n_events"], "ceiling_pos": r["ceiling_pos"],
                                   "ceiling_neg": r["ceiling_neg"], "runs": {}})
        c["runs"].update({k: v for k, v in r.items() if isinstance(v, dict)})
    variants = wanted or sorted({v for c in cases.values() for v in c["runs"]})
    print("| preset | layout | clean / events | ceiling (clean) | ceiling (clean + events) | "
          + " | ".join(f"{v}: F1 (F1 / ceiling), s" for v in variants) + " |")
    print("|" + "---|" * (5 + len(variants)))
    for (preset, seed, _m, _d), c in sorted(cases.items()):
        cells = []
        for v in variants:
            run = c["runs"].get(v)
            ceil = c["ceiling_pos"] if v == "base" else c["ceiling_neg"]
            cells.append("–" if run is None else f"{run['f1']:.3f} ({run['f1'] / ceil:.2f}), {run['seconds']:.0f}")
        print(f"| {preset} | {seed} | {c['n_clean']} / {c['n_events']} | {c['ceiling_pos']:.3f} | "
              f"{c['ceiling_neg']:.3f} | " + " | ".join(cells) + " |")
    means = []
    for v in variants:
        f1 = [c["runs"][v]["f1"] for c in cases.values() if v in c["runs"]]
        means.append(f"mean {sum(f1) / len(f1):.3f} ({len(f1)})" if f1 else "–")
    print("| mean | | | | | " + " | ".join(means) + " |")


if __name__ == "__main__":
    main()
