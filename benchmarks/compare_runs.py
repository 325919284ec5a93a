"""Compare two run folders of the same scene (e.g. serial and 2 ranks): q per cycle, step
sequence, Newton iterations and the per-step differences of the tip and the flow rate.

Usage: .venv/bin/python benchmarks/compare_runs.py DIR_A DIR_B [--json PATH]

JSON keys: ``a``, ``b`` (folders, ranks, steps, q_per_cycle, wall_time_s), ``q_rel_diff``
(per cycle |q_a - q_b| / |q_a|), ``same_steps`` (same number of steps), ``newton_differs_at``
(steps whose Newton iteration counts differ), ``max_rel_diff`` ({t, dt, tip_x, tip_y,
Q_right}: max over steps of |a - b| / max |a|), ``first_step_above_1e-8`` (per quantity).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from fsi_cutfem.io.timeseries import read_timeseries


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--json", default=None)
    o = ap.parse_args(argv)
    for d in (o.a, o.b):
        missing = [f for f in ("summary.json", "timeseries.csv") if not (Path(d) / f).exists()]
        if missing:
            ap.error(f"{d} is not a run folder (missing {', '.join(missing)})")
    sa, sb = (json.loads((Path(d) / "summary.json").read_text()) for d in (o.a, o.b))
    ta, tb = (read_timeseries(Path(d) / "timeseries.csv") for d in (o.a, o.b))
    n = min(ta["t"].size, tb["t"].size)
    qa, qb = np.asarray(sa["q_per_cycle"]), np.asarray(sb["q_per_cycle"])
    out = {"a": {"dir": o.a, **{k: sa.get(k) for k in ("ranks", "steps", "q_per_cycle",
                                                       "wall_time_s")}},
           "b": {"dir": o.b, **{k: sb.get(k) for k in ("ranks", "steps", "q_per_cycle",
                                                       "wall_time_s")}},
           "q_rel_diff": (np.abs(qa - qb) / np.abs(qa)).tolist() if qa.size == qb.size else None,
           "same_steps": bool(ta["t"].size == tb["t"].size),
           "newton_differs_at": np.flatnonzero(ta["newton"][:n] != tb["newton"][:n]).tolist(),
           "max_rel_diff": {}, "first_step_above_1e-8": {}}
    for k in ("t", "dt", "tip_x", "tip_y", "Q_right"):
        d = np.abs(ta[k][:n] - tb[k][:n]) / max(np.max(np.abs(ta[k][:n])), 1e-300)
        out["max_rel_diff"][k] = float(np.max(d))
        above = np.flatnonzero(d > 1e-8)
        out["first_step_above_1e-8"][k] = int(above[0]) if above.size else None
    txt = json.dumps(out, indent=2)
    if o.json:
        Path(o.json).parent.mkdir(parents=True, exist_ok=True)
        Path(o.json).write_text(txt + "\n")
    print(txt)


if __name__ == "__main__":
    main()
