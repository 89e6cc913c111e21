"""Write docs/study/demo_seeds.md: the demo's headline rows for several seeds, mean ± std.

    python docs/make_demo_seeds.py outputs/demo outputs/demo_seed1 outputs/demo_seed2 ...

Each argument is a demo ``--out`` folder (its ``results.json``); seed 0 is the tuning seed.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

ROWS = (("depth abs_rel ↓", "depth", "abs_rel"), ("depth a1 ↑", "depth", "a1"),
        ("snippet ATE 3-frame ↓ (m)", "pose", "ate3_mean"),
        ("snippet ATE 5-frame ↓ (m)", "pose", "ate5_mean"))


def _get(run: dict, part: str, key: str) -> float:
    return run[part]["cap 80 m"][key] if part == "depth" else run[part][key]


def main(folders: list[str]) -> str:
    runs = []
    for f in folders:
        r = json.loads((Path(f) / "results.json").read_text())
        seed = int(r["setting"].rsplit("seed", 1)[1])
        runs.append((seed, r))
    runs.sort(key=lambda x: x[0])
    cols = [("baseline", lambda r, p, k: _get(r["results"]["baseline"], p, k)),
            ("full objective", lambda r, p, k: _get(r["results"]["mask"], p, k)),
            ("trivial ref.", lambda r, p, k: _get(r["trivial"], p, k))]
    lines = ["| metric | seed | " + " | ".join(c for c, _ in cols) + " |",
             "|---|---|" + "---|" * len(cols)]
    for label, part, key in ROWS:
        for seed, r in runs:
            tag = f"{seed} (tuning)" if seed == 0 else str(seed)
            lines.append(f"| {label} | {tag} | " + " | ".join(
                f"{fn(r, part, key):.4f}" for _, fn in cols) + " |")
        other = [r for s, r in runs if s != 0]
        if len(other) > 1:
            lines.append(f"| {label} | **mean ± std, seeds ≠ 0** | " + " | ".join(
                f"**{np.mean([fn(r, part, key) for r in other]):.4f} ± "
                f"{np.std([fn(r, part, key) for r in other]):.4f}**" for _, fn in cols) + " |")
    # The acceptance ratios: depth abs_rel over the constant map's (target <= 0.6), snippet ATE
    # over straight-ahead motion's (target <= 1).
    for label, part, key in (ROWS[0], ROWS[2], ROWS[3]):
        for seed, r in runs:
            tag = f"{seed} (tuning)" if seed == 0 else str(seed)
            ref = cols[2][1](r, part, key)
            lines.append(f"| {label.split(' ↓')[0]} ÷ trivial | {tag} | " + " | ".join(
                f"{fn(r, part, key) / ref:.2f}" for _, fn in cols[:2]) + " | 1 |")
    def trained(r: dict, row: str) -> float:
        t = r["results"][row]["train"]
        return t["steps"] * t["seconds_per_step"]

    # A demo that found its rows' runs finished only evaluates them: its wall time is not the
    # training's, so each row's own training time is given too.
    walls = "; ".join(f"seed {s}: demo {r['wall_s']:.0f} s, training baseline "
                      f"{trained(r, 'baseline'):.0f} s / full {trained(r, 'mask'):.0f} s"
                      for s, r in runs)
    text = "\n".join(lines) + f"\n\nWall times (shared machine): {walls}.\n"
    Path("docs/study/demo_seeds.md").write_text(text)
    return text


if __name__ == "__main__":
    print(main(sys.argv[1:]))
