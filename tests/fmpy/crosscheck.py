"""Cross-check a scenario table: every row through `cradle run` and through the independent FMPy
master (master.py), on the same system, and every result cell compared.

Usage (also `make crosscheck SCENARIOS=... [ONLY=a,b] [SYSTEM=...] [TRIALS=N]`):

    python tests/fmpy/crosscheck.py --scenarios table.csv [--only a,b] [--system system.ssd]
        [--trials N] [--out DIR] [--cradle target/release/cradle]

For each scenario row it compares trials.csv (and fixation.csv / estimates.csv where the scenario
writes them): numbers must agree to 1e-9 (relative, or absolute below 1), other cells must be
equal, except the messages of failed trials (the two importers word them differently; both must
say "failed"). It prints one line per scenario (rows compared, trials that succeeded, the largest
difference) and exits with status 1 at the first disagreement, naming file, row and column.
A vendor's couch in the table's `couch` column is used by both masters.
"""
import argparse
import csv
import math
import os
import pathlib
import subprocess
import sys
import tempfile

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parents[1]
sys.path.insert(0, str(HERE))
import master  # noqa: E402

TOLERANCE = 1e-9


def read_rows(path):
    """A results CSV without its '#' provenance lines."""
    with open(path, newline="") as f:
        return list(csv.reader(l for l in f if not l.startswith("#")))


def close(a, b):
    if a == b:
        return True
    # A failed trial: both masters say so; the messages come from different importers.
    if a.startswith("failed") and b.startswith("failed"):
        return True
    try:
        x, y = float(a), float(b)
    except ValueError:
        return False
    if math.isnan(x) and math.isnan(y):
        return True
    return abs(x - y) <= TOLERANCE * max(1.0, abs(x), abs(y))


class Disagreement(Exception):
    pass


def compare(ours, theirs, what):
    """Every cell agrees; returns the largest absolute difference of numeric cells."""
    if ours[0] != theirs[0]:
        raise Disagreement(f"{what}: different columns: cradle {ours[0]} vs fmpy {theirs[0]}")
    if len(ours) != len(theirs):
        raise Disagreement(f"{what}: {len(ours)} rows from cradle, {len(theirs)} from fmpy")
    worst = 0.0
    for i, (a, b) in enumerate(zip(ours[1:], theirs[1:])):
        for col, x, y in zip(ours[0], a, b):
            if not close(x, y):
                raise Disagreement(f"{what} row {i + 1}, column {col}: cradle {x} vs fmpy {y}")
            try:
                worst = max(worst, abs(float(x) - float(y)))
            except ValueError:
                pass
    return worst


def scenario_names(path):
    with open(path, newline="") as f:
        rows = csv.DictReader(l for l in f if not l.lstrip().startswith("#"))
        return [r["name"].strip() for r in rows if (r.get("name") or "").strip()]


def crosscheck(cradle, system, scenarios, name, out, trials=None):
    """Runs scenario `name` through both masters into `out`; returns (worst difference, rows
    compared, successful trials, trials)."""
    out = pathlib.Path(out)
    cmd = [str(cradle), "run", "--system", str(system), "--scenarios", str(scenarios), "--only", name,
           "--out", str(out / "cradle"), "--threads", "1", "--no-plots"]
    if trials is not None:
        cmd += ["--trials", str(trials)]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise Disagreement(f"cradle run failed on {name}: {r.stderr.strip()}")
    args = ["--system", str(system), "--scenarios", str(scenarios), "--only", name,
            "--out", str(out / "fmpy_trials.csv"), "--fixation-out", str(out / "fmpy_fixation.csv"),
            "--estimates-out", str(out / "fmpy_estimates.csv")]
    if trials is not None:
        args += ["--trials", str(trials)]
    master.main(args)
    ours_dir = out / "cradle" / name
    ours = read_rows(ours_dir / "trials.csv")
    worst = compare(ours, read_rows(out / "fmpy_trials.csv"), f"{name}/trials.csv")
    rows = len(ours) - 1
    for f, theirs in [("fixation.csv", "fmpy_fixation.csv"), ("estimates.csv", "fmpy_estimates.csv")]:
        if (ours_dir / f).exists() != (out / theirs).exists():
            raise Disagreement(f"{name}/{f} written by one master only")
        if (ours_dir / f).exists():
            mine = read_rows(ours_dir / f)
            worst = max(worst, compare(mine, read_rows(out / theirs), f"{name}/{f}"))
            rows += len(mine) - 1
    col = {c: i for i, c in enumerate(ours[0])}
    all_trials = {row[col["trial"]] for row in ours[1:]}
    ok = {row[col["trial"]] for row in ours[1:] if row[col["status"]] == "ok"}
    return worst, rows, len(ok), len(all_trials)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    ap.add_argument("--scenarios", required=True, help="scenario table (CSV, see scenarios/README.md)")
    ap.add_argument("--only", help="comma-separated scenario names (default: every row)")
    ap.add_argument("--system", default=str(ROOT / "scenarios" / "system.ssd"), help="SSP .ssd")
    ap.add_argument("--trials", type=int, help="override every scenario's number of trials")
    ap.add_argument("--out", help="keep both masters' results here (default: a temporary folder)")
    ap.add_argument("--cradle", default=os.environ.get("CRADLE_BIN", str(ROOT / "target" / "release" / "cradle")))
    a = ap.parse_args(argv)
    names = scenario_names(a.scenarios)
    if a.only:
        wanted = [n.strip() for n in a.only.split(",") if n.strip()]
        missing = [n for n in wanted if n not in names]
        if missing:
            print(f"error: {a.scenarios}: no scenario {', '.join(missing)} (has {', '.join(names)})",
                  file=sys.stderr)
            return 2
        names = wanted
    with tempfile.TemporaryDirectory() as tmp:
        base = pathlib.Path(a.out) if a.out else pathlib.Path(tmp)
        for name in names:
            try:
                worst, rows, ok, n = crosscheck(a.cradle, a.system, a.scenarios, name, base / name, a.trials)
            except Disagreement as e:
                print(f"DISAGREE {e}", file=sys.stderr)
                return 1
            print(f"agree    {name}: {rows} rows, {ok} of {n} trials ok, largest difference {worst:.3e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
