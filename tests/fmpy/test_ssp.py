"""SSP archives written by `cradle ssp export` (issue #20 item 1), read by FMPy: the archive's
SystemStructure.ssd validates against the SSP 1.0 schemas FMPy ships (`read_ssd(validate=True)`),
every parameter set in resources/ validates (`read_ssv(validate=True)`), every component's
source is an FMU in the archive that FMPy reads, and every parameter of a set names a component
of the system and a variable its FMU has (SSP's system-level names: component.variable).
"""
import os
import pathlib
import subprocess
import zipfile

import pytest
from fmpy import read_model_description
from fmpy.ssp.ssd import read_ssd, read_ssv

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
