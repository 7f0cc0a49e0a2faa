"""Cross-check: the same FMU, input CSV and step run through FMPy and through `cradle simulate`
must give the same outputs (max abs difference <= 1e-12 in every column, every row).

FMPy is the independent reference here: it is another importer driving the same binary, so
any difference is a difference in master semantics (input interpolation, step grid, recording).
"""
import csv
import math
import subprocess

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.util import read_csv

from conftest import FMU_DIR, INPUTS

# (stop time, communication step) per model; one communication step = one correction iteration.
CASES = {
    "Couch": (6.0, 1.0),
    "XRay": (6.0, 1.0),
    "Membrane": (6.0, 1.0),
    "Controller": (6.0, 1.0),
    "Anatomy": (4.0, 1.0),
}


def _read_cradle_csv(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]

    def num(cell):
        low = cell.strip().lower()
        if low in ("true", "false"):
            return 1.0 if low == "true" else 0.0
        return float(cell)

    return header, np.array([[num(c) for c in r] for r in body], dtype=float)


@pytest.mark.parametrize("model", sorted(CASES))
def test_fmpy_and_cradle_agree(model, cradle_bin, tmp_path):
    fmu = FMU_DIR / f"{model}.fmu"
    inp = INPUTS / f"{model}.csv"
    stop, step = CASES[model]

    ref = simulate_fmu(str(fmu), start_time=0.0, stop_time=stop, step_size=step,
                       output_interval=step, input=read_csv(str(inp)))

    out = tmp_path / "cradle.csv"
    proc = subprocess.run([str(cradle_bin), "simulate", str(fmu), "--input", str(inp),
                           "--stop-time", repr(stop), "--step", repr(step), "--output", str(out)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    header, ours = _read_cradle_csv(out)

    assert header[0] == "time"
    md = read_model_description(str(fmu))
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    assert sorted(header[1:]) == sorted(outputs), "cradle records every output by default, as FMPy does"
    assert list(ref.dtype.names) == header, "same column order as FMPy (grouped by type)"
    assert ours.shape[0] == len(ref), f"rows: cradle {ours.shape[0]}, FMPy {len(ref)}"

    worst = 0.0
    for j, name in enumerate(header):
        theirs = np.asarray(ref[name], dtype=float)
        diff = np.max(np.abs(ours[:, j] - theirs))
        assert not math.isnan(diff), f"NaN in column {name}"
        assert diff <= 1e-12, f"{model}.{name}: max |cradle - FMPy| = {diff:.3e}"
        worst = max(worst, diff)
    print(f"{model}: {len(header) - 1} outputs x {ours.shape[0]} rows, max |diff| = {worst:.3e}")
