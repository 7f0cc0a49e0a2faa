"""The master algorithm cross-checked against an independent FMPy master (master.py).

Runs each row of scenarios/smoke.csv through `cradle run` and through master.py on the same
system and requires every value of trials.csv (and of fixation.csv / estimates.csv where the
scenario writes them) to agree to 1e-9 (relative, or absolute below 1) and every non-numeric
cell to be equal. The alignment rows (7 trials x 3 iterations) must each have at least 5
trials that succeed with 3 iterations (the acceptance of issue 6: agreement on >= 5 trials x
3 iterations), the fixation row at least one trial whose fixation test succeeds, the
multi-fraction row at least one completed fraction of a successful trial; failed
trials are compared only by their status, so a run where most fail would prove little.
The system is scenarios/system.ssd (its FMUs: `make fmus`), or the .ssd named by
$CRADLE_MASTER_SYSTEM; if one of its FMUs is missing, the tests fail with one line naming it.
The stand-in system of orchestrator/tests/master_support (real Couch and XRay, stand-in
Anatomy, Membrane and Controller), exported by the ignored Rust test `export_standin_system`,
is used only when asked for by name: CRADLE_MASTER_SYSTEM=standin (or CRADLE_MASTER_STANDIN=1).
Also reports the end-to-end time of both masters.
"""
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


def missing_fmus(ssd):
    """The FMU files that the components of `ssd` name and that do not exist."""
    root = ET.parse(ssd).getroot()
    base = ssd.parent
    return [base / c.get("source")
            for c in root.iter("{http://ssp-standard.org/SSP1/SystemStructureDescription}Component")
            if not (base / c.get("source")).is_file()]


def shown(path):
    """`path` relative to the workspace where it lies inside it (target/fmus/Anatomy.fmu)."""
    path = pathlib.Path(os.path.normpath(path))
    try:
        return path.relative_to(os.path.normpath(ROOT))
    except ValueError:
        return path


def standin_asked_for():
    return (os.environ.get("CRADLE_MASTER_SYSTEM") == "standin"
            or os.environ.get("CRADLE_MASTER_STANDIN") == "1")


@pytest.fixture(scope="module")
def system(tmp_path_factory):
    if standin_asked_for():
        out = tmp_path_factory.mktemp("standin")
        env = dict(os.environ, CRADLE_STANDIN_DIR=str(out))
        r = subprocess.run(["cargo", "test", "--release", "-q", "-p", "cradle", "--test", "master_run",
                            "export_standin_system", "--", "--ignored", "--exact"],
                           cwd=ROOT, env=env, capture_output=True, text=True)
        assert r.returncode == 0, f"exporting the stand-in system failed:\n{r.stdout}{r.stderr}"
        return out / "system.ssd"
    ssd = pathlib.Path(os.environ.get("CRADLE_MASTER_SYSTEM") or ROOT / "scenarios" / "system.ssd")
    if not ssd.is_file():
        pytest.fail(f"{shown(ssd)} missing (CRADLE_MASTER_SYSTEM names a .ssd, or `standin`)",
                    pytrace=False)
    missing = missing_fmus(ssd)
    if missing:
        pytest.fail(f"{shown(missing[0])} missing: run make fmus (or CRADLE_MASTER_SYSTEM=standin "
                    "for the stand-in system)", pytrace=False)
    return ssd


# The cell-by-cell comparison is crosscheck.py's (also `make crosscheck`); it raises
# crosscheck.Disagreement naming file, row and column.
from crosscheck import compare, read_rows  # noqa: E402


MIN_OK_TRIALS, MIN_ITERATIONS = 5, 3


@pytest.mark.parametrize("name", ["smoke_fc_ob", "smoke_nofc_noob", "smoke_fixation", "smoke_fractions"])
def test_fmpy_master_agrees_with_cradle(system, tmp_path, name):
    t0 = time.perf_counter()
    r = subprocess.run([str(CRADLE), "run", "--system", str(system), "--scenarios", str(SCENARIOS),
                        "--only", name, "--out", str(tmp_path / "out"), "--threads", "1", "--no-plots"],
                       capture_output=True, text=True)
    t_cradle = time.perf_counter() - t0
    assert r.returncode == 0, r.stderr
    t0 = time.perf_counter()
    master.main(["--system", str(system), "--scenarios", str(SCENARIOS), "--only", name,
                 "--out", str(tmp_path / "fmpy.csv"), "--fixation-out", str(tmp_path / "fmpy_fixation.csv"),
                 "--estimates-out", str(tmp_path / "fmpy_estimates.csv")])
    t_fmpy = time.perf_counter() - t0
    out = tmp_path / "out" / name
    ours = read_rows(out / "trials.csv")
    worst = compare(ours, read_rows(tmp_path / "fmpy.csv"), "trials.csv")
    col = {c: i for i, c in enumerate(ours[0])}
    iterations = {}
    for row in ours[1:]:
        if row[col["status"]] == "ok":
            iterations.setdefault(row[col["trial"]], set()).add(int(row[col["iteration"]]))
    full = [t for t, its in iterations.items() if len(its) >= MIN_ITERATIONS]
    n_trials = len({row[col["trial"]] for row in ours[1:]})
    print(f"\n{name}: {len(full)} of {n_trials} trials succeeded with >= {MIN_ITERATIONS} iterations; "
          f"{sum(1 for r in ours[1:] if r[col['status']] == 'ok')} rows of successful trials compared")
    fixation = (out / "fixation.csv").exists()
    for f, theirs in [("fixation.csv", "fmpy_fixation.csv"), ("estimates.csv", "fmpy_estimates.csv")]:
        assert (out / f).exists() == (tmp_path / theirs).exists(), f"{f} written by one master only"
        if (out / f).exists():
            rows = read_rows(out / f)
            worst = max(worst, compare(rows, read_rows(tmp_path / theirs), f))
            ok_rows = [r for r in rows[1:] if r[3] == "ok"]
            print(f"{name}: {f}: {len(ok_rows)} rows of successful trials compared")
            if f == "fixation.csv":
                assert ok_rows, (f"{name}: no trial's fixation test succeeded on {system}, so fixation.csv "
                                 "agreement is not shown (see the failed trials' status in trials.csv)")
    if (out / "estimates.csv").exists():
        est = read_rows(out / "estimates.csv")
        ok_fractions = [r for r in est[1:] if r[3] == "ok" and r[6] == "ok"]
        assert ok_fractions, f"{name}: no fraction completed, so estimates.csv agreement is not shown"
    elif not fixation:
        assert len(full) >= MIN_OK_TRIALS, (
            f"{name}: only {len(full)} of {n_trials} trials succeeded with >= {MIN_ITERATIONS} iterations "
            f"on {system}; the FMPy agreement needs >= {MIN_OK_TRIALS} (failed trials are compared by status "
            f"only; their reasons are in {out / 'run.json'})")
    print(f"largest difference {worst:.3e}; end to end: cradle {t_cradle:.3f} s (process, 1 thread), "
          f"fmpy master {t_fmpy:.3f} s, ratio {t_fmpy / t_cradle:.1f}")


def build_vendor_couch(tmp_path):
    """tests/cfmu/vendor_couch.c (a couch written to fmus/couch/README.md's contract, once per
    process, no seed, no saturated output) compiled with the system C compiler and zipped."""
    import zipfile
    cfmu = ROOT / "tests" / "cfmu"
    so = tmp_path / "vendor_couch.so"
    subprocess.run(["cc", "-shared", "-fPIC", "-O1", "-o", str(so), str(cfmu / "vendor_couch.c"), "-lm"],
                   check=True)
    fmu = tmp_path / "VendorCouch.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        z.write(cfmu / "vendor_couch.xml", "modelDescription.xml")
        z.write(so, "binaries/linux64/vendor_couch.so")
    return fmu


def test_fmpy_master_agrees_with_cradle_on_a_vendor_couch(system, tmp_path):
    """A vendor's couch in a scenario's `couch` column: FMPy validates it, and both masters
    run the same patients through it and agree to 1e-9, as on our couch."""
    fmu = build_vendor_couch(tmp_path)
    from fmpy.validation import validate_fmu
    problems = validate_fmu(str(fmu))
    assert not problems, problems
    table = tmp_path / "vendor.csv"
    table.write_text("name,seed,trials,iterations,rois,couch,offset_sd_rz_deg\n"
                     "vendor,11,5,3,body+skull,VendorCouch.fmu,4\n")
    r = subprocess.run([str(CRADLE), "run", "--system", str(system), "--scenarios", str(table),
                        "--out", str(tmp_path / "out"), "--threads", "2", "--no-plots"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "can be instantiated only once per process" in r.stderr, r.stderr
    master.main(["--system", str(system), "--scenarios", str(table), "--only", "vendor",
                 "--out", str(tmp_path / "fmpy.csv")])
    ours = read_rows(tmp_path / "out" / "vendor" / "trials.csv")
    worst = compare(ours, read_rows(tmp_path / "fmpy.csv"), "trials.csv")
    col = {c: i for i, c in enumerate(ours[0])}
    ok = {row[col["trial"]] for row in ours[1:] if row[col["status"]] == "ok"}
    assert len(ok) >= 3, f"only {len(ok)} of 5 trials succeeded through the vendor couch"
    print(f"\nvendor couch: {len(ok)} of 5 trials ok; largest difference {worst:.3e}")


def test_crosscheck_cli_agrees_and_reports_a_disagreement(system, tmp_path, capsys):
    """`make crosscheck` (crosscheck.py): exit 0 and one line per scenario when the masters
    agree; a changed cell is reported by file, row and column; an unknown scenario is refused."""
    import crosscheck
    assert crosscheck.main(["--scenarios", str(SCENARIOS), "--only", "smoke_nofc_noob",
                            "--system", str(system), "--out", str(tmp_path)]) == 0
    # 7 trials x 3 iterations = 21 rows, every trial completing in both masters (with the
    # point contact and the relief valve one trial failed in both alike: 19 rows).
    assert "agree    smoke_nofc_noob: 21 rows, 7 of 7 trials ok" in capsys.readouterr().out
    ours = read_rows(tmp_path / "smoke_nofc_noob" / "cradle" / "smoke_nofc_noob" / "trials.csv")
    theirs = read_rows(tmp_path / "smoke_nofc_noob" / "fmpy_trials.csv")
    col = ours[0].index("true_rx_deg")
    theirs[3][col] = repr(float(theirs[3][col]) * (1 + 1e-6) + 1e-6)
    with pytest.raises(crosscheck.Disagreement, match=r"t row 3, column true_rx_deg: cradle "):
        crosscheck.compare(ours, theirs, "t")
    assert crosscheck.main(["--scenarios", str(SCENARIOS), "--only", "nope", "--system", str(system)]) == 2
    assert "no scenario nope" in capsys.readouterr().err


def test_master_refuses_a_sequence_it_does_not_follow():
    # master.py steps the default sequence only: scenarios/system.ssd declares it; a sixth
    # component with a step of its own is refused in one line, before any FMU is loaded.
    text = (ROOT / "scenarios" / "system.ssd").read_text()
    master.check_sequence(ET.fromstring(text), "system.ssd")
    controller = '<seq:Step component="controller" role="controller"/>'
    assert text.count(controller) == 1
    monitored = text.replace(controller, '<seq:Step component="monitor"/>' + controller)
    with pytest.raises(SystemExit) as e:
        master.check_sequence(ET.fromstring(monitored), "monitored.ssd")
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith("monitored.ssd: the org.cradle.sequence") \
        and "monitor (no role)" in msg, msg
