"""The master algorithm cross-checked against an independent FMPy master (master.py).

Runs each row of scenarios/smoke.csv (5 trials, 3 iterations) through `cradle run` and
through master.py on the same system and requires every trials.csv value to agree to 1e-9
(relative, or absolute below 1) and every non-numeric cell to be equal. The system is
scenarios/system.ssd when all of its FMUs exist, otherwise the stand-in system of
orchestrator/tests/master_support (real Couch and XRay, stand-in Anatomy, Membrane and
Controller), exported by the ignored Rust test `export_standin_system`.
Also reports the end-to-end time of both masters (the benchmark of the issue's item 6).
"""
import csv
import math
import os
import pathlib
import subprocess
import sys
import time
import xml.etree.ElementTree as ET

import pytest

from conftest import ROOT

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import master  # noqa: E402

SCENARIOS = ROOT / "scenarios" / "smoke.csv"
CRADLE = pathlib.Path(os.environ.get("CRADLE_BIN", ROOT / "target" / "release" / "cradle"))


def system_fmus_exist(ssd):
    root = ET.parse(ssd).getroot()
    base = ssd.parent
    return all((base / c.get("source")).is_file()
               for c in root.iter("{http://ssp-standard.org/SSP1/SystemStructureDescription}Component"))


@pytest.fixture(scope="module")
def system(tmp_path_factory):
    if os.environ.get("CRADLE_MASTER_SYSTEM"):
        return pathlib.Path(os.environ["CRADLE_MASTER_SYSTEM"])
    real = ROOT / "scenarios" / "system.ssd"
    if os.environ.get("CRADLE_MASTER_STANDIN") != "1" and system_fmus_exist(real):
        return real
    out = tmp_path_factory.mktemp("standin")
    env = dict(os.environ, CRADLE_STANDIN_DIR=str(out))
    subprocess.run(["cargo", "test", "--release", "-q", "-p", "cradle", "--test", "master_run",
                    "export_standin_system", "--", "--ignored", "--exact"],
                   cwd=ROOT, env=env, check=True, capture_output=True)
    return out / "system.ssd"


def read_rows(path):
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
    return abs(x - y) <= 1e-9 * max(1.0, abs(x), abs(y))


@pytest.mark.parametrize("name", ["smoke_fc_ob", "smoke_nofc_noob"])
def test_fmpy_master_agrees_with_cradle(system, tmp_path, name):
    t0 = time.perf_counter()
    r = subprocess.run([str(CRADLE), "run", "--system", str(system), "--scenarios", str(SCENARIOS),
                        "--only", name, "--out", str(tmp_path / "out"), "--threads", "1", "--no-plots"],
                       capture_output=True, text=True)
    t_cradle = time.perf_counter() - t0
    assert r.returncode == 0, r.stderr
    t0 = time.perf_counter()
    master.main(["--system", str(system), "--scenarios", str(SCENARIOS), "--only", name,
                 "--out", str(tmp_path / "fmpy.csv")])
    t_fmpy = time.perf_counter() - t0
    ours = read_rows(tmp_path / "out" / name / "trials.csv")
    theirs = read_rows(tmp_path / "fmpy.csv")
    assert ours[0] == theirs[0], "same columns"
    assert len(ours) == len(theirs) and len(ours) >= 1 + 5, (len(ours), len(theirs))
    trials = {row[0] for row in ours[1:]}
    assert len(trials) >= 5
    ok = [row for row in ours[1:] if row[5] == "ok"]
    print(f"\n{name}: {len(ok)} rows of successful trials compared value by value")
    worst = 0.0
    for i, (a, b) in enumerate(zip(ours[1:], theirs[1:])):
        for col, x, y in zip(ours[0], a, b):
            assert close(x, y), f"row {i + 1}, column {col}: cradle {x} vs fmpy {y}"
            try:
                worst = max(worst, abs(float(x) - float(y)))
            except ValueError:
                pass
    print(f"\nlargest difference {worst:.3e}; end to end: cradle {t_cradle:.3f} s (process, 1 thread), "
          f"fmpy master {t_fmpy:.3f} s, ratio {t_fmpy / t_cradle:.1f}")
