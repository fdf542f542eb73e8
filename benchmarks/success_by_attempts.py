"""Success rates of ``untwine bench`` logs over the first N attempts of every episode.

Compares runs of different lengths (a 50-attempt run against a 25-attempt one) on
equal terms: the metrics of ``untwine.bench.metrics`` on each episode's first
``--first`` attempts, per policy and shape, with the average over the shapes.

Run: python benchmarks/success_by_attempts.py --first 25 LOG.json [LOG.json ...]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from untwine.bench.metrics import compute_metrics
from untwine.cell import AttemptRecord


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("logs", nargs="+", type=Path)
    ap.add_argument("--first", type=int, default=50)
    args = ap.parse_args()
    for path in args.logs:
        doc = json.loads(path.read_text())
        cfg = doc["config"]
        print(
            f"{path.name}: {cfg.get('collision', 'capsule')} / {cfg.get('physics', 'default')}, "
            f"first {args.first} attempts"
        )
        groups: dict[tuple[str, str], list[AttemptRecord]] = {}
        for a in doc["attempts"]:
            if a["index"] < args.first:
                groups.setdefault((a["policy"], a["shape"]), []).append(AttemptRecord.from_dict(a))
        policies = list(dict.fromkeys(p for p, _ in groups))
        shapes = list(dict.fromkeys(s for _, s in groups))
        print(f"{'policy':10s}" + "".join(f"{s:>13s}" for s in shapes) + "     avg  invalid")
        for p in policies:
            rates, invalid = [], 0
            for s in shapes:
                recs = groups.get((p, s), [])
                invalid += sum(1 for r in recs if not r.valid)
                m = compute_metrics(recs, 0)
                rates.append(None if m.success_rate is None else 100 * m.success_rate)
            got = [r for r in rates if r is not None]
            avg = f"{sum(got) / len(got):8.1f}" if got else "       -"
            cells = "".join("            -" if r is None else f"{r:13.1f}" for r in rates)
            print(f"{p:10s}{cells}{avg}  {invalid}")


if __name__ == "__main__":
    main()
