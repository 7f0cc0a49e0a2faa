"""Shared fixtures for the FMPy-side tests.

These tests use FMPy (pinned in the Makefile) as an importer that this project did not write:
`fmpy validate`, `fmpy simulate` and raw ctypes calls through FMPy's FMU2Slave. They expect
`make fmus` to have written target/fmus/*.fmu and `cargo build --release` the `cradle` binary.
"""
import os
import pathlib

import pytest

ROOT = pathlib.Path(os.environ.get("CRADLE_ROOT", pathlib.Path(__file__).resolve().parents[2]))
FMU_DIR = ROOT / "target" / "fmus"
CRADLE = ROOT / "target" / "release" / "cradle"
INPUTS = pathlib.Path(__file__).resolve().parent / "inputs"


def all_fmus():
    fmus = sorted(FMU_DIR.glob("*.fmu"))
    if not fmus:
        raise RuntimeError(f"no FMUs in {FMU_DIR}: run `make fmus` first")
    return fmus


@pytest.fixture(scope="session")
def cradle_bin():
    if not CRADLE.exists():
        raise RuntimeError(f"{CRADLE} missing: run `cargo build --release -p cradle` first")
    return CRADLE
