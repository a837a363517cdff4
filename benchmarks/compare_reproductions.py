"""How far two reproductions of the same settings differ, simulation by simulation.

    python benchmarks/compare_reproductions.py REPRO_A REPRO_B

Made for a default run (batches of 40) against ``--simulations-per-batch 1`` (each
simulation alone, which equals ``warehouse train``): the batches differ by float rounding
only, so this counts how many simulations' greedy Table 3.1 results and returns changed, how
many episode sequences are identical, and from which episode the others first diverge. Prints
a markdown table.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def load(folder: Path) -> dict[str, dict]:
    return {
        p.stem: json.loads(p.read_text()) for p in sorted((folder / "simulations").glob("*.json"))
    }


def first_difference(a: list, b: list) -> int | None:
    """1-based episode where two sequences first differ; None if equal."""
    for i, (x, y) in enumerate(zip(a, b), start=1):
        if x != y:
            return i
    return None if len(a) == len(b) else min(len(a), len(b)) + 1


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("a", type=Path)
    parser.add_argument("b", type=Path)
    args = parser.parse_args()
    a, b = load(args.a), load(args.b)
    common = sorted(set(a) & set(b), key=lambda n: (int(n.split("-")[0][3:]), n))
    settings = [json.loads((f / "settings.json").read_text()) for f in (args.a, args.b)]
    if settings[0] != settings[1]:
        raise SystemExit("the two reproductions have different settings")
    print(f"{args.a} (batches of {_sizes(a)}) against {args.b} (batches of {_sizes(b)})")
    print(f"{len(common)} simulations in both\n")
    print(
        "| experiment | simulations | identical episodes | greedy result changed | greedy "
        "return changed | first differing episode (median) |"
    )
    print("| --- | --- | --- | --- | --- | --- |")
    totals = [0, 0, 0, 0]
    for experiment in sorted({int(n.split("-")[0][3:]) for n in common}):
        names = [n for n in common if n.startswith(f"exp{experiment}-")]
        firsts = [first_difference(a[n]["returns"], b[n]["returns"]) for n in names]
        same = sum(f is None for f in firsts)
        result = sum(a[n]["greedy"]["result"] != b[n]["greedy"]["result"] for n in names)
        ret = sum(a[n]["greedy"]["return"] != b[n]["greedy"]["return"] for n in names)
        diverged = sorted(f for f in firsts if f is not None)
        median = diverged[len(diverged) // 2] if diverged else "-"
        print(f"| {experiment} | {len(names)} | {same} | {result} | {ret} | {median} |")
        for i, v in enumerate((len(names), same, result, ret)):
            totals[i] += v
    print(f"| all | {totals[0]} | {totals[1]} | {totals[2]} | {totals[3]} | |")


def _sizes(sims: dict[str, dict]) -> str:
    sizes = sorted({s.get("simulations_in_batch", s.get("batch_size")) for s in sims.values()})
    return ", ".join(str(s) for s in sizes)


if __name__ == "__main__":
    main()
