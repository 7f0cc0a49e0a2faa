"""FMI 2.0 calling-sequence and argument checks from a client that is not our importer.

Each wrong call must return fmi2Error (FMPy raises FMICallException with status 3), log a
message through the logger callback that says what was wrong, and leave the process alive.
The expected behaviour is the FMI 2.0 standard's (section 4.2.4 state machine; 2.1.7 for
set/get rules), not our implementation's.
"""
import math
import shutil
import tempfile
from ctypes import byref, c_uint

import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
from fmpy import calloc, free
from fmpy.logging import addLoggerProxy

from conftest import FMU_DIR

FMI2_ERROR = 3


# FMPy's logger proxy (fmpy/logging) keeps the Python logger in ONE static C variable per
# process: every addLoggerProxy call overwrites it. So this module installs a single logger,
# kept alive for the whole process, and routes messages into one list; a per-test logger that
# is garbage-collected after its test would leave that C pointer dangling for later tests.
MESSAGES = []


def _log(env, instance, status, category, message):
    MESSAGES.append((status, category.decode(), message.decode()))


CALLBACKS = fmi2CallbackFunctions()
CALLBACKS.logger = fmi2CallbackLoggerTYPE(_log)
CALLBACKS.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
CALLBACKS.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
addLoggerProxy(byref(CALLBACKS))  # formats the variadic message like a C logger


class Slave:
    """An FMPy FMU2Slave whose log messages are collected in MESSAGES."""

    def __init__(self, fmu_path):
        self.md = read_model_description(str(fmu_path))
        self.dir = extract(str(fmu_path), unzipdir=tempfile.mkdtemp())
        self.first_message = len(MESSAGES)
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName="seq")
        self.fmu.instantiate(callbacks=CALLBACKS, loggingOn=False)

    @property
    def messages(self):
        return MESSAGES[self.first_message:]

    def vr(self, name):
        return next(v.valueReference for v in self.md.modelVariables if v.name == name)

    def first(self, causality, type_="Real"):
        return next(v for v in self.md.modelVariables if v.causality == causality and v.type == type_)

    def last_message(self):
        msgs = self.messages
        assert msgs, "a failing call must log why"
        return msgs[-1][2]

    def initialize(self):
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def close(self):
        try:
            self.fmu.freeInstance()
        finally:
            shutil.rmtree(self.dir, ignore_errors=True)


@pytest.fixture(params=["Couch", "XRay", "Membrane", "Anatomy", "Controller", "Plant"])
def slave(request):
    s = Slave(FMU_DIR / f"{request.param}.fmu")
    yield s
    s.close()


def expect_error(slave, call, *words):
    with pytest.raises(FMICallException) as exc:
        call()
    assert exc.value.status == FMI2_ERROR
    msg = slave.last_message()
    for w in words:
        assert w.lower() in msg.lower(), f"log message {msg!r} should mention {w!r}"
    return msg


def test_do_step_before_initialization_is_an_error(slave):
    expect_error(slave, lambda: slave.fmu.doStep(0.0, 1.0), "fmi2DoStep")


def test_set_real_on_an_output_is_an_error(slave):
    out = slave.first("output")
    slave.initialize()
    expect_error(slave, lambda: slave.fmu.setReal([out.valueReference], [1.0]), out.name)


def test_null_value_pointer_is_an_error(slave):
    inp = slave.first("input")
    slave.initialize()
    vr = (c_uint * 1)(inp.valueReference)
    expect_error(slave, lambda: slave.fmu.fmi2SetReal(slave.fmu.component, vr, 1, None), "null")
    expect_error(slave, lambda: slave.fmu.fmi2GetReal(slave.fmu.component, vr, 1, None), "null")


def test_nan_on_an_input_is_an_error(slave):
    inp = slave.first("input")
    slave.initialize()
    expect_error(slave, lambda: slave.fmu.setReal([inp.valueReference], [math.nan]), inp.name)


def test_unknown_value_reference_is_an_error(slave):
    slave.initialize()
    unknown = max(v.valueReference for v in slave.md.modelVariables) + 1000
    expect_error(slave, lambda: slave.fmu.getReal([unknown]), str(unknown))


def test_value_outside_declared_bounds_is_an_error(slave):
    # Above the first declared max; an FMU whose reals have a min only (Couch: the sigmas >= 0)
    # gets a value below its first declared min.
    reals = [v for v in slave.md.modelVariables
             if v.causality in ("input", "parameter") and v.type == "Real"]
    above = [v for v in reals if v.max is not None]
    below = [v for v in reals if v.min is not None]
    assert above or below, f"{slave.md.modelName} declares no bounded real input or parameter"
    if above:
        v = above[0]
        outside = float(v.max) + 1.0 + abs(float(v.max))
    else:
        v = below[0]
        outside = float(v.min) - 1.0 - abs(float(v.min))
    expect_error(slave, lambda: slave.fmu.setReal([v.valueReference], [outside]), v.name)


def test_after_an_error_the_process_lives_and_a_new_instance_works(slave):
    # fmi2DoStep in state Instantiated: the spec makes this an error; the instance must still be
    # freeable, and another instance of the same FMU in the same process must work normally.
    expect_error(slave, lambda: slave.fmu.doStep(0.0, 1.0))
    other = Slave(FMU_DIR / f"{slave.md.modelName}.fmu")
    try:
        other.initialize()
        other.fmu.doStep(0.0, 1.0)
    finally:
        other.close()


def test_fmu_state_round_trip_is_bit_identical(slave):
    slave.initialize()
    outs = [v.valueReference for v in slave.md.modelVariables
            if v.causality == "output" and v.type == "Real"]
    slave.fmu.doStep(0.0, 1.0)
    state = slave.fmu.getFMUstate()
    blob = slave.fmu.serializeFMUstate(state)
    slave.fmu.doStep(1.0, 1.0)
    first = slave.fmu.getReal(outs)
    # roll back through the in-memory state ...
    slave.fmu.setFMUstate(state)
    slave.fmu.doStep(1.0, 1.0)
    assert slave.fmu.getReal(outs) == first
    # ... and through the serialized bytes
    restored = slave.fmu.deSerializeFMUstate(blob)
    slave.fmu.setFMUstate(restored)
    slave.fmu.doStep(1.0, 1.0)
    assert slave.fmu.getReal(outs) == first
    slave.fmu.freeFMUstate(state)
    slave.fmu.freeFMUstate(restored)


def test_a_wrong_guid_is_refused_after_a_right_one_in_the_same_binary(slave):
    # FMI 2.0 section 2.1.5: fmi2Instantiate checks fmuGUID against the binary's. The binary
    # remembers its GUID after the first instantiation (the slave fixture's, right GUID); a
    # second FMU2Slave on the same unzipped folder loads the same library, so this checks the
    # remembered value, in both directions.
    wrong = "{00000000-0000-0000-0000-000000000000}"
    other = FMU2Slave(guid=wrong, unzipDirectory=slave.dir,
                      modelIdentifier=slave.md.coSimulation.modelIdentifier, instanceName="wrong")
    with pytest.raises(Exception):
        other.instantiate(callbacks=CALLBACKS, loggingOn=False)
    msg = slave.last_message()
    assert wrong in msg and slave.md.guid in msg, msg
    right = FMU2Slave(guid=slave.md.guid, unzipDirectory=slave.dir,
                      modelIdentifier=slave.md.coSimulation.modelIdentifier, instanceName="right")
    right.instantiate(callbacks=CALLBACKS, loggingOn=False)
    try:
        right.setupExperiment(startTime=0.0)
        right.enterInitializationMode()
        right.exitInitializationMode()
    finally:
        right.freeInstance()
