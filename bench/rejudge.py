"""Re-judge an evaluation's answers with this checkout's offline judge: how many verdicts move.

    python -m bench.rejudge runs/eval/metrics.json [...]

For a change of the answer normaliser (``annotators/answers.py``): each flight's recorded answer
is scored again against its reference (``annotators.judges.offline_score``; correct above 4, as
QAC counts), nothing is flown, and the flights whose correct/incorrect verdict moves are listed.
SSR and evidence SSR count a flight's correctness, so a verdict that moves moves them.
"""
from __future__ import annotations

import argparse
import json

from annotators.judges import offline_score


def moved(metrics: dict) -> dict[str, tuple[int, list[tuple]]]:
    out = {}
    for name, p in metrics["policies"].items():
        flights = [r for r in p["episodes"] if r.get("scored") and r.get("answer") is not None]
        changed = []
        for r in flights:
            now = offline_score(r["reference"], r["answer"], r["question"])
            if (now > 4) != r["correct"]:
                changed.append((r["episode"], r["seed"], r["reference"], r["answer"], r["score"], now))
        out[name] = (len(flights), changed)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.rejudge", description=__doc__.splitlines()[0])
    ap.add_argument("metrics", nargs="+", help="fgeqa eval's metrics.json files")
    for path in ap.parse_args(argv).metrics:
        with open(path) as f:
            result = moved(json.load(f))
        for name, (n, changed) in result.items():
            print(f"{path}: {name}: {len(changed)} of {n} verdicts move")
            for c in changed:
                print("  ", *c)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
