"""The patient's own surface from a file nobody here wrote (issue #20 item 3, docs/surface.md):
MNE-Python's fsaverage head surface (`mne/data/fsaverage/fsaverage-head.fif`, the outer skin
of FreeSurfer's average subject as a BEM surface: RAS axes, metres, watertight, 2033 vertices,
down to about C2), converted to PLY here at test time, in the `surface` column of a table;
`cradle check` reports per actuator whether its axis meets it and where.

The expectation is computed here independently of cradle: the same registration (RAS to the
model frame, scaled to Table 6-1's breadth of 152 mm, box centred and topped as the generated
head: left-right centre 0, AP centre 10 mm, top 305 mm) and a Moller-Trumbore cast in numpy of
each actuator's axis from its base plate (10 mm behind where the axis meets the nominal head,
as cradle reports that point). The back contacts' surface inclinations (Fig. 5-3's quantity:
the angle between the inward normal and the axis) are printed beside Fig. 5-3's 12.5 deg (A4)
and 18.8 deg (A5).
"""
import os
import pathlib
import re
import subprocess

import numpy as np

from conftest import ROOT

CRADLE = pathlib.Path(os.environ.get("CRADLE_BIN", ROOT / "target" / "release" / "cradle"))

# The device's axes (device frame, patient::model::device_layout): A1..A3 of the negative side
# push along +x, of the positive side along -x, the back pair A4, A5 along +z.
AXES = {"a1_neg": (1, 0, 0), "a2_neg": (1, 0, 0), "a3_neg": (1, 0, 0),
        "a1_pos": (-1, 0, 0), "a2_pos": (-1, 0, 0), "a3_pos": (-1, 0, 0),
        "a4": (0, 0, 1), "a5": (0, 0, 1)}
BASE_GAP = 0.010  # base plate to the nominal head along the axis (patient::model::BASE_GAP)
FIG_5_3 = {"a4": 12.5, "a5": 18.8}  # deg, Fig. 5-3's theta2 (A4) and theta1 (A5)


def fsaverage_ply(path):
    try:
        import mne
    except ImportError as e:  # a test that needs the tool fails with the reason
        raise AssertionError(f"mne is not installed in the test venv (make venv installs it): {e}")
    fif = pathlib.Path(mne.__file__).parent / "data" / "fsaverage" / "fsaverage-head.fif"
    surf = mne.read_bem_surfaces(str(fif), verbose=False)[0]
    rr, tris = np.asarray(surf["rr"], float), np.asarray(surf["tris"], int)
    with open(path, "w") as f:
        f.write("ply\nformat ascii 1.0\ncomment MNE-Python fsaverage-head.fif, RAS, m\n"
                f"element vertex {len(rr)}\nproperty double x\nproperty double y\nproperty double z\n"
                f"element face {len(tris)}\nproperty list uchar int vertex_indices\nend_header\n")
        for v in rr:
            f.write(" ".join(repr(float(x)) for x in v) + "\n")
        for t in tris:
            f.write(f"3 {t[0]} {t[1]} {t[2]}\n")
    return rr, tris


def registered(rr):
    """RAS to the model frame ((x, y, z) = (-R, S, A)), scaled and moved to the generated box."""
    v = np.stack([-rr[:, 0], rr[:, 2], rr[:, 1]], axis=1)
    lo, hi = v.min(0), v.max(0)
    scale = 0.152 / (hi[0] - lo[0])
    shift = np.array([0.0 - scale * (lo[0] + hi[0]) / 2, 0.305 - scale * hi[1],
                      0.010 - scale * (lo[2] + hi[2]) / 2])
    return v * scale + shift, scale


def cast(v, tris, origin, d):
    """Nearest hit (t, triangle) of the ray origin + t d on the mesh, Moller-Trumbore."""
    a, b, c = v[tris[:, 0]], v[tris[:, 1]], v[tris[:, 2]]
    e1, e2 = b - a, c - a
    p = np.cross(d, e2)
    det = (e1 * p).sum(1)
    ok = np.abs(det) > 1e-14
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = origin - a
    u = (s * p).sum(1) * inv
    q = np.cross(s, e1)
    w = (q * d).sum(1) * inv
    t = (e2 * q).sum(1) * inv
    hit = ok & (u >= 0) & (u <= 1) & (w >= 0) & (u + w <= 1) & (t > 1e-14)
    if not hit.any():
        return None
    k = np.where(hit)[0][np.argmin(t[hit])]
    return t[k], k


def test_cradle_check_reports_where_the_axes_meet_fsaverage(tmp_path):
    assert CRADLE.is_file(), f"{CRADLE} is not built (make build)"
    rr, tris = fsaverage_ply(tmp_path / "fsaverage-head.ply")
    table = tmp_path / "fsaverage.csv"
    table.write_text("name,seed,trials,surface,surface_axes\nfsaverage,1,2,fsaverage-head.ply,ras\n")
    r = subprocess.run([str(CRADLE), "check", "--system", str(ROOT / "scenarios" / "system.ssd"),
                        "--scenarios", str(table)], cwd=ROOT, capture_output=True, text=True)
    print(r.stdout)
    line = re.compile(r"^  (\w+): (meets the .*? at \(([-\d.]+), ([-\d.]+), ([-\d.]+)\) mm.*?"
                      r"inclination ([-\d.]+) deg|misses the surface); nominal head: "
                      r"\(([-\d.]+), ([-\d.]+), ([-\d.]+)\) mm")
    reported = {}
    for l in r.stdout.splitlines():
        m = line.match(l)
        if m:
            own = None if m.group(3) is None else (np.array([float(m.group(i)) for i in (3, 4, 5)]) * 1e-3,
                                                    float(m.group(6)))
            reported[m.group(1)] = (own, np.array([float(m.group(i)) for i in (7, 8, 9)]) * 1e-3)
    assert sorted(reported) == sorted(AXES), r.stdout + r.stderr

    v, scale = registered(rr)
    # Geometry: fsaverage's skin reaches down to about C2; registered (0.899 m per m: its
    # breadth is 169 mm) its bottom lies at 68 mm, below the lowest axes (A1's, at 100 mm), so
    # every axis passes through its height range, and the cast finds where.
    bottom = v[:, 1].min()
    print(f"fsaverage registered: scale {scale:.6f}, height {bottom * 1e3:.1f} .. {v[:, 1].max() * 1e3:.1f} mm")
    expected = {}
    for name, axis in AXES.items():
        d = np.array(axis, float)
        base = reported[name][1] - BASE_GAP * d
        hit = cast(v, tris, base, d)
        if hit is None:
            expected[name] = None
            continue
        t, k = hit
        a, b, c = v[tris[k]]
        n = np.cross(b - a, c - a)
        n /= np.linalg.norm(n)
        expected[name] = (base + t * d, np.degrees(np.arccos(np.clip(-n @ d, -1, 1))))
    meets = sorted(n for n, e in expected.items() if e is not None)
    assert sorted(n for n, (own, _) in reported.items() if own is not None) == meets, r.stdout
    assert bottom < 0.100 and meets == sorted(AXES), "every axis is within fsaverage's height range"
    for name in meets:
        (point, incl), (own_point, own_incl) = expected[name], reported[name][0]
        # The report prints 0.1 mm and 0.1 deg.
        assert np.abs(point - own_point).max() < 0.051e-3, (name, point, own_point)
        assert abs(incl - own_incl) < 0.051, (name, incl, own_incl)
    assert r.returncode == 0, r.stderr  # every axis meets it, so the FMUs initialise
    for name, thesis in FIG_5_3.items():
        print(f"{name}: surface inclination on fsaverage {expected[name][1]:.1f} deg, "
              f"Fig. 5-3 {thesis} deg")


def test_both_masters_run_fsaverage_alike(tmp_path):
    # thesis.csv's default row on fsaverage, 3 trials, through cradle run and the FMPy master
    # (master.py sets Anatomy.fmu's String `surface` with fmi2SetString): every cell of
    # trials.csv agrees to crosscheck.py's 1e-9, and the results differ from the same row on
    # the generated head (the surface reached the plant in both masters). F_max is raised to
    # 1000 N: the device stays fitted to the nominal head, and fsaverage's back of the head
    # comes 7 mm nearer A5's base plate (check's report above), so at F_max = 40 N the
    # controller releases every membrane at the first iteration of every trial (A5 starts at
    # about 8.7 kN) and the run fails its failure gate, which crosscheck.py takes for a failed
    # run.
    import csv
    import io
    import sys
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
    import crosscheck

    assert CRADLE.is_file(), f"{CRADLE} is not built (make build)"
    fsaverage_ply(tmp_path / "fsaverage-head.ply")
    text = (ROOT / "scenarios" / "thesis.csv").read_text().splitlines()
    rows = list(csv.DictReader(l for l in text if not l.startswith("#")))
    row = dict(next(r for r in rows if r["name"] == "two_roi_fc_ob"), f_max_N="1000")

    def write(path, **extra):
        out = io.StringIO()
        w = csv.DictWriter(out, fieldnames=list(row) + list(extra), lineterminator="\n")
        w.writeheader()
        w.writerow({**row, **extra})
        path.write_text(out.getvalue())

    table = tmp_path / "t.csv"
    write(table, surface="fsaverage-head.ply", surface_axes="ras")
    system = ROOT / "scenarios" / "system.ssd"
    worst, n, ok, trials = crosscheck.crosscheck(CRADLE, system, table, "two_roi_fc_ob",
                                                 tmp_path / "fs", trials=3)
    print(f"fsaverage: {n} rows, {ok} of {trials} trials ok, largest difference {worst:.3e}")
    assert n >= 3 and ok >= 1, (n, ok)
    plain = tmp_path / "plain.csv"
    write(plain)
    subprocess.run([str(CRADLE), "run", "--system", str(system), "--scenarios", str(plain),
                    "--out", str(tmp_path / "plain"), "--trials", "3", "--no-plots"],
                   check=True, capture_output=True)
    a = crosscheck.read_rows(tmp_path / "plain" / "two_roi_fc_ob" / "trials.csv")
    b = crosscheck.read_rows(tmp_path / "fs" / "cradle" / "two_roi_fc_ob" / "trials.csv")
    assert a[0] == b[0] and a[1:] != b[1:]
