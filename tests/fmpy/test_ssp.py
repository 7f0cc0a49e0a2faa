"""SSP archives written by `cradle ssp export` (issue #20 item 1), read by FMPy: the archive's
SystemStructure.ssd validates against the SSP 1.0 schemas FMPy ships (`read_ssd(validate=True)`),
every parameter set in resources/ validates (`read_ssv(validate=True)`), every component's
source is an FMU in the archive that FMPy reads, and every parameter of a set names a component
of the system and a variable its FMU has (SSP's system-level names: component.variable). The
plant variant (`--plant`, Plant.fmu in place of the anatomy and its membranes) runs in FMPy's
generic master, `simulate_ssp`.
"""
import math
import os
import pathlib
import subprocess
import zipfile

import pytest
from fmpy import read_model_description
from fmpy.ssp.ssd import Parameter, read_ssd, read_ssv

from conftest import ROOT

CRADLE = pathlib.Path(os.environ.get("CRADLE_BIN", ROOT / "target" / "release" / "cradle"))


@pytest.fixture(scope="module")
def archive(tmp_path_factory):
    out = tmp_path_factory.mktemp("ssp") / "cradle.ssp"
    assert CRADLE.is_file(), f"{CRADLE} is not built (make build)"
    subprocess.run([str(CRADLE), "ssp", "export", "--system", str(ROOT / "scenarios" / "system.ssd"),
                    "--scenarios", str(ROOT / "scenarios" / "thesis.csv"), "--out", str(out)],
                   cwd=ROOT, check=True, capture_output=True)
    return out


def test_the_exported_system_validates_and_its_fmus_are_in_it(archive, tmp_path):
    ssd = read_ssd(str(archive), validate=True)
    names = zipfile.ZipFile(archive).namelist()
    components = list(ssd.system.elements)
    assert len(components) == 12  # couch, xray, anatomy, controller, 8 membranes
    for c in components:
        assert c.source.startswith("resources/") and c.source in names, c.source


def test_every_parameter_set_validates_and_names_variables_the_fmus_have(archive, tmp_path):
    ssd = read_ssd(str(archive), validate=True)
    z = zipfile.ZipFile(archive)
    variables = {}
    for c in ssd.system.elements:
        path = tmp_path / pathlib.Path(c.source).name
        if not path.exists():
            path.write_bytes(z.read(c.source))
        md = read_model_description(str(path))
        variables[c.name] = {v.name for v in md.modelVariables}
    sets = [n for n in z.namelist() if n.startswith("resources/") and n.endswith(".ssv")]
    rows = [l.split(",")[0] for l in (ROOT / "scenarios" / "thesis.csv").read_text().splitlines()
            if l and not l.startswith("#")][1:]
    assert sorted(sets) == sorted(f"resources/{r}.ssv" for r in rows)
    for s in sets:
        ps = read_ssv(str(archive), s, validate=True)
        assert ps.parameters, s
        for p in ps.parameters:
            component, variable = p.name.split(".", 1)
            assert variable in variables[component], f"{s}: {p.name}"


# --- the plant variant (issue #20 item 2): Plant.fmu in place of the anatomy and the membranes --

@pytest.fixture(scope="module")
def plant_archive(tmp_path_factory):
    out = tmp_path_factory.mktemp("ssp") / "cradle-plant.ssp"
    assert CRADLE.is_file(), f"{CRADLE} is not built (make build)"
    subprocess.run([str(CRADLE), "ssp", "export", "--plant", "--system", str(ROOT / "scenarios" / "system.ssd"),
                    "--scenarios", str(ROOT / "scenarios" / "thesis.csv"), "--out", str(out)],
                   cwd=ROOT, check=True, capture_output=True)
    return out


def test_the_plant_variant_validates_and_names_variables_its_fmus_have(plant_archive, tmp_path):
    ssd = read_ssd(str(plant_archive), validate=True)
    z = zipfile.ZipFile(plant_archive)
    names = sorted(c.name for c in ssd.system.elements)
    assert names == ["controller", "couch", "plant", "xray"]
    variables = {}
    for c in ssd.system.elements:
        assert c.source in z.namelist(), c.source
        path = tmp_path / pathlib.Path(c.source).name
        path.write_bytes(z.read(c.source))
        md = read_model_description(str(path), validate=True)
        variables[c.name] = {v.name for v in md.modelVariables}
        for k in c.connectors:
            assert k.name in variables[c.name], f"{c.name}.{k.name}"
    sets = [n for n in z.namelist() if n.endswith(".ssv")]
    assert len(sets) == 14, sets  # one per row of thesis.csv
    for s in sets:
        for p in read_ssv(str(plant_archive), s, validate=True).parameters:
            component, variable = p.name.split(".", 1)
            assert variable in variables[component], f"{s}: {p.name}"


def skull_errors(result, reference):
    """The skull's 3D rotation (deg) and translation (mm) errors at each communication point:
    the norms of the pose components' differences from the reference (Eq. B-1, as cradle)."""
    out = []
    for row in result:
        e = [row[f"plant.skull_{a}"] - reference[i] for i, a in enumerate(AXES)]
        out.append((math.degrees(math.sqrt(sum(x * x for x in e[:3]))),
                    1e3 * math.sqrt(sum(x * x for x in e[3:]))))
    return out


AXES = ["rx", "ry", "rz", "tx", "ty", "tz"]


def test_fmpy_simulate_ssp_runs_the_plant_variant_and_the_skull_error_falls(plant_archive):
    """FMPy's generic master (simulate_ssp: every FMU steps once per communication step from
    the others' last outputs, no loop solving) on the plant variant with two_roi_fc_ob's
    parameter set: 5 steps of 1 s, none discarded (FMPy raises on fmi2Discard), and the skull's
    error after step 5 is below its error after step 1, in rotation and in translation. The
    patient lies with a body offset of one standard deviation of Eq. (7-39) along each axis the
    row draws (rz 1 deg, tx and ty sqrt(5) mm): the parameter sets leave the offset, which is
    drawn per trial, out."""
    from fmpy.ssp.simulation import simulate_ssp
    ps = read_ssv(str(plant_archive), "resources/two_roi_fc_ob.ssv", validate=True)
    # FMPy 0.3.32's read_ssv keeps Boolean values as the strings 'true'/'false', and
    # simulate_ssp sets a Boolean to `value != 0.0` (its source: "TODO: convert literals"),
    # which makes every Boolean parameter true; give it Python booleans.
    for p in ps.parameters:
        if p.type == "Boolean" and isinstance(p.value, str):
            p.value = p.value == "true"
    values = {p.name: p.value for p in ps.parameters}
    # The controller aligns to its planned reference, which the set holds.
    reference = [float(values[f"controller.planned_skull_{a}"]) for a in AXES]
    for name, value in [("plant.body_offset_rz", math.radians(1.0)),
                        ("plant.body_offset_tx", math.sqrt(5.0) * 1e-3),
                        ("plant.body_offset_ty", math.sqrt(5.0) * 1e-3)]:
        p = Parameter()
        p.name, p.type, p.value = name, "Real", value
        ps.parameters.append(p)
    result = simulate_ssp(str(plant_archive), stop_time=5.0, step_size=1.0, parameter_set=ps)
    assert len(result) == 5
    errors = skull_errors(result, reference)
    print("skull error per step (deg, mm):", [f"{r:.3f}/{t:.2f}" for r, t in errors])
    (r1, t1), (r5, t5) = errors[0], errors[-1]
    assert r5 < r1 and t5 < t1, errors
