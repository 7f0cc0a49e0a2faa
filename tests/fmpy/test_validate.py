"""`fmpy validate` on every FMU this project builds, and a plain `fmpy simulate` with defaults."""
import pytest
from fmpy import simulate_fmu
from fmpy.validation import validate_fmu

from conftest import all_fmus


@pytest.mark.parametrize("fmu", all_fmus(), ids=lambda p: p.stem)
def test_fmpy_validate_reports_no_problem(fmu):
    problems = validate_fmu(str(fmu))
    assert problems == [], "\n".join(problems)


@pytest.mark.parametrize("fmu", all_fmus(), ids=lambda p: p.stem)
def test_fmpy_simulates_with_defaults(fmu):
    # Three communication steps of 1 s with start values only: FMPy must accept the FMU end to end.
    result = simulate_fmu(str(fmu), start_time=0.0, stop_time=3.0, step_size=1.0, output_interval=1.0)
    assert len(result) == 4
    for name in result.dtype.names:
        col = result[name]
        if col.dtype.kind == "f":
            assert all(v == v for v in col), f"NaN in output {name}"
