"""An independent master for the cradle system, written with FMPy's FMU2Slave.

It runs one scenario row of a scenario table on the system of an SSP .ssd with the same
algorithm as `cradle run` (orchestrator/master/src/algorithm/), written again from its description
rather than translated: the same seeds (SplitMix64 trial seeds, ChaCha20 body offsets with
Box-Muller, component seeds), the same order per correction iteration (controller -> couch ->
anatomy + membranes, the algebraic loop solved by fmi2GetFMUstate/fmi2SetFMUstate rollback
-> X-ray -> controller) and writes the same trials.csv (without the '#' provenance lines).
It follows only that default sequence: a system whose org.cradle.sequence annotation declares
another (other names, another order, a component of its own) is refused in one line.

Usage: python master.py --system system.ssd --scenarios table.csv --only NAME --out trials.csv
       [--fixation-out fixation.csv] [--estimates-out estimates.csv] [--trials N]
       [--loop-tolerance 1e-12] [--loop-max-iterations 50] [--timing]

--timing prints one line `timing: {json}` on stderr: the wall time of the run (reading the .ssd
to the last trial, as `total_s`), of loading and instantiating the system (`load_s`) and the
time spent in the FMUs' C functions after instantiation (`fmu_s`, measured
around each ctypes call after instantiation, so it includes ctypes' own argument conversion:
an upper bound of the FMU time, and the master's overhead `total_s - fmu_s` a lower bound).

Only the scenario columns the algorithm reads are interpreted. The columns' defaults, and
which FMU variables the plain parameter columns set (with their SI factors and checks), come
from scenarios/columns.json, the table cradle reads them from; the rest is written here.
"""
import argparse
import csv
import json
import math
import os
import struct
import sys
import time
import xml.etree.ElementTree as ET

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

MASK64 = (1 << 64) - 1
GOLDEN_GAMMA = 0x9E3779B97F4A7C15
AXES = ["rx", "ry", "rz", "tx", "ty", "tz"]
ROIS = ["body", "c5", "c2", "skull"]
COUCH_SALT, XRAY_SALT, CONTROLLER_SALT = 1, 2, 3
MEMBRANE_SALT = 4  # membrane i (0-based, .ssd order of the loop members) gets MEMBRANE_SALT + i
MOMENT_INPUTS = ["moment_x", "moment_y", "moment_z"]
# Fixation moment type -> axis of the anatomy frame (Fig. 6-2: x LR, y CC, z AP).
MOMENT_AXIS = {"extension": 0, "axial_rotation": 1, "lateral_bending": 2}


# ---------------------------------------------------------------- seeds (scenarios/README.md)
def splitmix64(x):
    z = (x + GOLDEN_GAMMA) & MASK64
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK64
    return z ^ (z >> 31)


def trial_seed(seed, trial):
    return splitmix64(seed ^ ((trial * GOLDEN_GAMMA) & MASK64))


def component_seed(seed, salt):
    return splitmix64((seed + salt) & MASK64) >> 33


# ------------------------------------------------- ChaCha20 (RFC 7539 block, 64-bit counter)
def _rotl(v, c):
    return ((v << c) & 0xFFFFFFFF) | (v >> (32 - c))


def _quarter(s, a, b, c, d):
    s[a] = (s[a] + s[b]) & 0xFFFFFFFF; s[d] = _rotl(s[d] ^ s[a], 16)
    s[c] = (s[c] + s[d]) & 0xFFFFFFFF; s[b] = _rotl(s[b] ^ s[c], 12)
    s[a] = (s[a] + s[b]) & 0xFFFFFFFF; s[d] = _rotl(s[d] ^ s[a], 8)
    s[c] = (s[c] + s[d]) & 0xFFFFFFFF; s[b] = _rotl(s[b] ^ s[c], 7)


class ChaCha20:
    """rand_chacha 0.3's ChaCha20Rng: key from the seed, 64-bit block counter in words 12-13,
    stream 0 in words 14-15; output words in block order; next_u64 = lo | hi << 32."""

    def __init__(self, seed32):
        self.key = list(struct.unpack("<8I", seed32))
        self.counter = 0
        self.buf = []

    @classmethod
    def seed_from_u64(cls, state):
        # rand_core 0.6 SeedableRng::seed_from_u64: PCG32 fills the 32-byte seed, 4 bytes a step.
        mul, inc = 6364136223846793005, 11634580027462260723
        out = b""
        for _ in range(8):
            state = (state * mul + inc) & MASK64
            xorshifted = (((state >> 18) ^ state) >> 27) & 0xFFFFFFFF
            rot = state >> 59
            x = ((xorshifted >> rot) | (xorshifted << ((32 - rot) & 31))) & 0xFFFFFFFF
            out += struct.pack("<I", x)
        return cls(out)

    def _block(self):
        c = [0x61707865, 0x3320646E, 0x79622D32, 0x6B206574]
        init = c + self.key + [self.counter & 0xFFFFFFFF, self.counter >> 32, 0, 0]
        s = list(init)
        for _ in range(10):
            _quarter(s, 0, 4, 8, 12); _quarter(s, 1, 5, 9, 13)
            _quarter(s, 2, 6, 10, 14); _quarter(s, 3, 7, 11, 15)
            _quarter(s, 0, 5, 10, 15); _quarter(s, 1, 6, 11, 12)
            _quarter(s, 2, 7, 8, 13); _quarter(s, 3, 4, 9, 14)
        self.counter += 1
        self.buf += [(a + b) & 0xFFFFFFFF for a, b in zip(s, init)]

    def next_u32(self):
        if not self.buf:
            self._block()
        return self.buf.pop(0)

    def next_u64(self):
        lo = self.next_u32()
        hi = self.next_u32()
        return lo | (hi << 32)

    def uniform(self):
        return (self.next_u64() >> 11) * (1.0 / (1 << 53))


def draw_body_offsets(seed, sd, fractions):
    rng = ChaCha20.seed_from_u64(seed)
    out = []
    for _ in range(fractions):
        p = []
        for s in sd:
            u1 = rng.uniform()
            u2 = rng.uniform()
            z = math.sqrt(-2.0 * math.log(1.0 - u1)) * math.cos(2.0 * math.pi * u2)
            p.append(s * z)
        out.append(p)
    return out


# ------------------------------------------------------------------------- scenario row
COLUMNS_JSON = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "scenarios",
                            "columns.json")
with open(COLUMNS_JSON) as _f:
    COLUMNS = {c["name"]: c for c in json.load(_f)["columns"]}
FMI_TYPE = {"Real": "r", "Integer": "i", "Boolean": "b"}


def si_value(column, cell):
    """A checked cell of a plain column (columns.json's kind) as its targets take it."""
    c = COLUMNS[column]
    if c["kind"] == "boolean":
        if cell not in ("true", "false"):
            raise SystemExit(f"column {column}: `{cell}` is not true or false")
        return cell == "true"
    if c["kind"] == "choice":
        if cell not in c["choices"]:
            raise SystemExit(f"column {column}: `{cell}` is not one of {c['choices']}")
        return c["choices"].index(cell)
    x = float(cell)
    if not (math.isfinite(x) and (x > 0 or (c["bound"] == ">=0" and x == 0))):
        raise SystemExit(f"column {column}: `{cell}` is not a number {c['bound']}")
    return x * c["si"]


def read_scenario(path, name):
    with open(path, newline="") as f:
        lines = [l for l in f if not l.lstrip().startswith("#")]
    for row in csv.DictReader(lines):
        row = {k.strip(): (v or "").strip() for k, v in row.items()}
        if row["name"] == name:
            break
    else:
        raise SystemExit(f"no scenario {name} in {path}")

    unknown = set(row) - set(COLUMNS)
    if unknown:
        raise SystemExit(f"{path}: unknown columns {sorted(unknown)}")

    def get(col):
        v = row.get(col, "")
        return v if v != "" else COLUMNS[col]["default"]

    def b(col):
        return get(col) == "true"

    d2r = math.pi / 180.0
    sd = [float(get("offset_sd_rx_deg")) * d2r, float(get("offset_sd_ry_deg")) * d2r,
          float(get("offset_sd_rz_deg")) * d2r, float(get("offset_sd_tx_mm")) / 1e3,
          float(get("offset_sd_ty_mm")) / 1e3, float(get("offset_sd_tz_mm")) / 1e3]
    fixation = get("fixation_moment")
    couch = get("couch")  # a vendor's couch: a path relative to the table's folder
    couch = None if couch == "default" else os.path.join(os.path.dirname(os.path.abspath(path)), couch)
    # The patient's own surface (Anatomy.fmu's String `surface`): a path relative to the table.
    surface = get("surface")
    surface = None if surface == "" else os.path.join(os.path.dirname(os.path.abspath(path)), surface)
    # The plain parameters: (component, variable, type, value) for every target of a column
    # that has them, in the table's order.
    plain = [(*t.split("."), FMI_TYPE[c["type"]], si_value(c["name"], get(c["name"])))
             for c in COLUMNS.values() if "type" in c for t in c["targets"]]
    return dict(couch=couch, surface=surface, plain=plain,
        surface_axes={"model": 0, "ras": 1}[get("surface_axes")],
        name=name, seed=int(row["seed"]), trials=int(get("trials")),
        iterations=int(get("iterations")), rois=get("rois").split("+"), sd=sd,
        parameter_estimation=b("parameter_estimation"),
        measurement_noise=b("measurement_noise"), couch_error=b("couch_error"),
        relief_valve=b("relief_valve"),
        force_noise_sd=float(get("force_noise_sd_N")), f_max=si_value("f_max_N", get("f_max_N")),
        stop_rule=get("stop_rule"),
        rot_tol=si_value("align_tol_rot_deg", get("align_tol_rot_deg")),
        trans_tol=si_value("align_tol_trans_mm", get("align_tol_trans_mm")),
        fractions=int(get("fractions")), neck_length_scale=float(get("neck_length_scale")),
        head_mass=float(get("head_mass_kg")),
        head_mass_factor=float(get("head_mass_factor_per_10_fractions")),
        fixation=None if fixation == "none" else (fixation, float(get("fixation_moment_Nm"))),
    )


def bindings(s, seed, fraction, offset):
    """(component, variable, type, value, required), as algorithm::bindings."""
    b = [("couch", "seed", "i", component_seed(seed, COUCH_SALT), False),
         ("xray", "seed", "i", component_seed(seed, XRAY_SALT), False)]
    if not s["couch_error"]:
        b += [("couch", "sigma_rotation", "r", 0.0, False), ("couch", "sigma_translation", "r", 0.0, False)]
    for r in ROIS:
        b.append(("xray", f"enabled_{r}", "b", r in s["rois"], False))
    if not s["measurement_noise"]:
        b += [("xray", "sigma_rotation", "r", 0.0, True), ("xray", "sigma_translation", "r", 0.0, True)]
    for a, v in zip(AXES, offset):
        b.append(("anatomy", f"body_offset_{a}", "r", v, True))
    mass = s["head_mass"] * s["head_mass_factor"] ** (fraction / 10.0)
    b.append(("anatomy", "head_mass", "r", mass, False))
    mask = sum({"body": 1, "c5": 2, "c2": 4, "skull": 8}[r] for r in s["rois"])
    b.append(("anatomy", "rois", "i", mask, False))
    b += [(c, v, t, x, False) for c, v, t, x in s["plain"]]  # columns.json's plain parameters
    if s["surface"] is not None:  # the plant only; the nominal model keeps the generated head
        b += [("anatomy", "surface_axes", "i", s["surface_axes"], True),
              ("anatomy", "surface", "s", s["surface"], True)]
    b += [("controller", "seed", "i", component_seed(seed, CONTROLLER_SALT), False),
          ("controller", "require_observability", "b", len(s["rois"]) > 1, False)]
    for r in ROIS:
        b.append(("controller", f"use_{r}", "b", r in s["rois"], False))
    return b


def member_bindings(s, seed, members):
    """The membranes' force measurement noise (v_F, Sec. 7-5-1 step 4) and seeds, and the
    relief valve (Sec. 5-4-4): fitted or not (required when not), set for F_max."""
    sd = s["force_noise_sd"] if s["measurement_noise"] else 0.0
    b = []
    for i, m in enumerate(members):
        b.append((m, "force_noise_sd", "r", sd, False))
        b.append((m, "seed", "i", component_seed(seed, MEMBRANE_SALT + i), False))
        b.append((m, "relief_valve", "b", s["relief_valve"], not s["relief_valve"]))
        if s["relief_valve"] and i < 6:  # the side actuators (S_N = [I6 0]), as cradle
            b.append((m, "relief_force", "r", s["f_max"], False))
    return b


# ------------------------------------------------------------------------------ system
NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
      "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
      "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues"}


class Released(Exception):
    """The controller released every membrane (status 5): the trial or fraction ends (as cradle)."""


class PlanningError(Exception):
    """The planning step failed: the trial has no reference to align to (as cradle's
    TrialFailure::Planning, which ends the trial whatever the number of fractions)."""


class ComponentError(Exception):
    """An FMI call of component `component` failed."""

    def __init__(self, component, error):
        super().__init__(f"component `{component}`: {error}")
        self.component = component


class Component:
    def __init__(self, name, path):
        self.name = name
        self.md = read_model_description(path)
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.dir = extract(path)
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate()
        self.fresh = True
        self.params = []
        self.inputs = []   # (source component, source name, destination vr, type)
        self.cache = {}    # output name -> value, read after init / step / feedthrough
        self.outputs = []  # names cached

    def type_of(self, name):
        t = self.vars[name].type
        return {"Real": "r", "Integer": "i", "Enumeration": "i", "Boolean": "b"}[t]

    def set(self, name, t, value):
        vr = [self.vars[name].valueReference]
        if t == "r":
            self.fmu.setReal(vr, [float(value)])
        elif t == "i":
            self.fmu.setInteger(vr, [int(value)])
        elif t == "s":
            self.fmu.setString(vr, [str(value)])
        else:
            self.fmu.setBoolean(vr, [bool(value)])

    def refresh(self):
        try:
            self._refresh()
        except Exception as e:
            raise ComponentError(self.name, e) from e

    def _refresh(self):
        for n in self.outputs:
            t = self.type_of(n)
            vr = [self.vars[n].valueReference]
            self.cache[n] = (self.fmu.getReal(vr) if t == "r" else
                             self.fmu.getInteger(vr) if t == "i" else self.fmu.getBoolean(vr))[0]


# The sequence of one correction iteration this master follows (component, role): cradle's
# default (orchestrator/master/src/sequence.rs), declared or not in the .ssd's annotation.
SEQUENCE_TYPE = "org.cradle.sequence"
SEQUENCE_NS = "urn:org.cradle:sequence"
DEFAULT_SEQUENCE = [("couch", "couch"), ("anatomy", "loop"), ("xray", "imager"),
                    ("controller", "controller")]


def check_sequence(root, ssd):
    """Refuses, in one line, a system whose sequence annotation is not the default one."""
    system = root.find(f"{{{NS['ssd']}}}System")
    for a in system.findall(f"{{{NS['ssd']}}}Annotations/{{{NS['ssc']}}}Annotation"):
        if a.get("type") != SEQUENCE_TYPE:
            continue
        steps = [(e.get("component"), e.get("role")) for e in a.iter(f"{{{SEQUENCE_NS}}}Step")]
        if steps != DEFAULT_SEQUENCE:
            order = ", ".join(f"{c} ({r or 'no role'})" for c, r in steps)
            raise SystemExit(f"{ssd}: the {SEQUENCE_TYPE} annotation steps {order}; this master "
                             "follows only couch, anatomy (loop), xray, controller")


class System:
    def __init__(self, ssd, sources=None):
        """`sources` replaces the FMU of named components (a scenario's couch)."""
        sources = sources or {}
        root = ET.parse(ssd).getroot()
        check_sequence(root, ssd)
        base = os.path.dirname(os.path.abspath(ssd))
        self.components = {}
        self.order = []
        for c in root.iter(f"{{{NS['ssd']}}}Component"):
            name = c.get("name")
            path = sources.get(name) or os.path.join(base, c.get("source").removeprefix("file:"))
            comp = Component(name, path)
            for p in c.iter(f"{{{NS['ssv']}}}Parameter"):
                child = list(p)[0]
                tag = child.tag.split("}")[1]
                t = {"Real": "r", "Integer": "i", "Boolean": "b"}[tag]
                v = child.get("value")
                v = float(v) if t == "r" else int(v) if t == "i" else v == "true"
                comp.params.append((p.get("name"), t, v))
            self.components[comp.name] = comp
            self.order.append(comp.name)
        self.links = []
        for k in root.iter(f"{{{NS['ssd']}}}Connection"):
            a, ac, b, bc = (k.get("startElement"), k.get("startConnector"), k.get("endElement"),
                            k.get("endConnector"))
            self.links.append((a, ac, b, bc))
            src, dst = self.components[a], self.components[b]
            if ac not in src.outputs:
                src.outputs.append(ac)
            dst.inputs.append((a, ac, bc, dst.type_of(bc)))

    def probe(self, comp, name):
        c = self.components[comp]
        if name not in c.outputs:
            c.outputs.append(name)

    def propagate_into(self, name):
        c = self.components[name]
        try:
            for src, sname, dname, t in c.inputs:
                c.set(dname, t, self.components[src].cache[sname])
        except Exception as e:
            raise ComponentError(name, e) from e

    def step(self, name, k):
        c = self.components[name]
        try:
            c.fmu.doStep(currentCommunicationPoint=k * 1.0, communicationStepSize=1.0)
        except Exception as e:
            raise ComponentError(name, e) from e
        c.refresh()

    def initialise(self, name, values):
        try:
            self._initialise(name, values)
        except ComponentError:
            raise
        except Exception as e:
            raise ComponentError(name, e) from e

    def _initialise(self, name, values):
        c = self.components[name]
        if not c.fresh:
            c.fmu.reset()
        c.fresh = False
        c.fmu.setupExperiment(startTime=0.0)
        c.fmu.enterInitializationMode()
        for n, t, v in c.params:
            c.set(n, t, v)
        for n, t, v in values:
            c.set(n, t, v)
        c.fmu.exitInitializationMode()
        c.refresh()


class TimedFunction:
    """A ctypes FMI function whose calls add their duration to clock[0] (see --timing)."""

    def __init__(self, f, clock):
        self.f, self.clock = f, clock
        self.restype, self.argtypes = f.restype, f.argtypes
        self.argnames = getattr(f, "argnames", [])

    def __call__(self, *args):
        t0 = time.perf_counter()
        r = self.f(*args)
        self.clock[0] += time.perf_counter() - t0
        return r


def loop_converged(changes, tol):
    """Whether the loop has converged after the tries whose largest changes of a loop value
    are `changes` (m, in order): the last change is within `tol`, or the observed rate
    rho = d_n / d_(n-1) < 1 bounds the distance of the last try's compressions from the fixed
    point, rho / (1 - rho) * d_n (the a-posteriori bound of a contraction), by `tol`."""
    last = changes[-1]
    if last <= tol:
        return True
    if len(changes) < 2:
        return False
    rho = last / changes[-2]
    return rho < 1.0 and rho / (1.0 - rho) * last <= tol


class Master:
    def enable_timing(self):
        """Measure the time spent in the FMUs' functions from now on (self.fmu_clock[0], s)."""
        self.fmu_clock = [0.0]
        for c in self.sys.components.values():
            fns = c.fmu._functions
            for name in list(fns):
                fns[name] = TimedFunction(fns[name], self.fmu_clock)

    def __init__(self, ssd, tol, max_iter, sources=None):
        self.sys = System(ssd, sources)
        self.tol, self.max_iter = tol, max_iter
        C = self.sys.components
        into = {l[0] for l in self.sys.links if l[2] == "anatomy"}
        out_of = {l[2] for l in self.sys.links if l[0] == "anatomy"}
        self.members = [n for n in self.sys.order if n in into and n in out_of
                        and n not in ("couch", "xray", "controller")]
        self.tear = [(l[1], l[2]) for l in self.sys.links if l[0] == "anatomy" and l[2] in self.members]
        for r in ROIS:
            for a in AXES:
                if f"{r}_{a}" in C["anatomy"].vars:
                    self.sys.probe("anatomy", f"{r}_{a}")
                if f"measured_{r}_{a}" in C["xray"].vars:
                    self.sys.probe("xray", f"measured_{r}_{a}")
            if f"valid_{r}" in C["xray"].vars:
                self.sys.probe("xray", f"valid_{r}")
        for m in self.members:
            self.sys.probe(m, "force")
        if "status" in C["controller"].vars:
            self.sys.probe("controller", "status")
        if "stability_margin" in C["anatomy"].vars:  # as cradle: Plan::stability_margin
            self.sys.probe("anatomy", "stability_margin")
        # The controller's parameter estimates (Sec. 7-4): its outputs named estimated_*.
        self.estimates = [v.name for v in C["controller"].md.modelVariables
                          if v.name.startswith("estimated_") and v.causality == "output"]
        for n in self.estimates:
            self.sys.probe("controller", n)
        self.state = None
        self.controller_step = 0
        # A controller that takes a planned reference (algorithm::Plan::has_planned_reference);
        # one without these parameters (a vendor's) keeps its own reference poses.
        cv = C["controller"].vars
        self.has_planned = "use_planned_reference" in cv and all(
            f"planned_{r}_{a}" in cv for r in ROIS for a in AXES)
        self.planned = None  # (what it was planned from, poses): once per scenario

    def free_state(self):
        if self.state is not None:
            try:  # as cradle: a failed free (the FMU in its error state) is ignored
                self.sys.components["anatomy"].fmu.freeFMUState(self.state)
            except Exception:
                pass
            self.state = None

    def planned_reference(self, s):
        """The planning step (algorithm::planned_reference): the patient's own ROI poses at the
        controller's reference configuration. Controller initialised with the fraction-0
        bindings (trial 0's seeds); couch (execution error zero), anatomy and membranes with
        the fraction-0 bindings and a zero body offset; the controller's initial outputs into
        the couch, one couch step and the loop of step 0; the anatomy's poses of the scenario's
        ROIs (zero for the others)."""
        seed = trial_seed(s["seed"], 0)
        zero = [0.0] * 6
        bs = bindings(s, seed, 0, zero) + member_bindings(s, seed, self.members)
        key = repr(bs)
        if self.planned is not None and self.planned[0] == key:
            return self.planned[1]
        C = self.sys.components
        self.free_state()
        ctl = C["controller"]
        self.sys.initialise("controller",
                            [(v, t, x) for c, v, t, x, _r in bs if c == "controller" and v in ctl.vars])
        for name in ["couch", "anatomy"] + self.members:
            vals = [(v, t, x) for c, v, t, x, _r in bs if c == name and v in C[name].vars]
            if name == "couch":
                vals += [(n, "r", 0.0) for n in ("sigma_rotation", "sigma_translation") if n in C[name].vars]
            self.sys.initialise(name, vals)
        self.sys.propagate_into("couch")
        self.sys.step("couch", 0)
        self.solve_loop(0)
        A = C["anatomy"]
        poses = [[float(A.cache[f"{r}_{a}"]) if r in s["rois"] and f"{r}_{a}" in A.vars else 0.0 for a in AXES]
                 for r in ROIS]
        for r, p in zip(ROIS, poses):
            if not all(math.isfinite(x) for x in p):
                raise RuntimeError(f"the anatomy's {r} pose at the reference configuration is not finite")
        self.free_state()
        self.planned = (key, poses)
        return poses

    def solve_loop(self, k):
        """The anatomy-membrane loop of step k with rollback; returns the number of tries."""
        A = self.sys.components["anatomy"]
        if self.state is not None:
            A.fmu.freeFMUState(self.state)
        self.state = A.fmu.getFMUState()
        changes = []
        omega = 1.0  # relaxation of the next try, as cradle's algebraic_loop (module docs)
        for attempt in range(1, self.max_iter + 1):
            if attempt > 1:
                A.fmu.setFMUState(self.state)
            sent = [A.cache[n] for n, _ in self.tear]
            for m in self.members:
                self.sys.propagate_into(m)
                self.sys.components[m].refresh()
            self.sys.propagate_into("anatomy")
            self.sys.step("anatomy", k)
            change = max(abs(A.cache[n] - old) for (n, _), old in zip(self.tear, sent))
            if math.isnan(change):
                raise RuntimeError(f"step {k}: the loop values are not finite after try {attempt}")
            changes.append(change)
            if loop_converged(changes, self.tol):
                for m in self.members:
                    self.sys.propagate_into(m)
                    self.sys.step(m, k)
                return attempt
            if len(changes) >= 2 and change >= changes[-2]:
                omega *= 0.5
            elif omega < 1.0:  # a damped try that contracted: back towards the undamped try
                omega = min(2.0 * omega, 1.0)
            if omega < 1.0:
                for (n, _), old in zip(self.tear, sent):
                    A.cache[n] = old + omega * (A.cache[n] - old)
        raise RuntimeError(f"step {k}: the algebraic loop did not converge")

    def renew(self):
        """After a failed trial: fmi2Reset of every instance (as cradle does)."""
        for c in self.sys.components.values():
            c.fmu.reset()
            c.fresh = True

    def set_moment(self, m):
        A = self.sys.components["anatomy"]
        for n, v in zip(MOMENT_INPUTS, m):
            A.set(n, "r", v)

    def skull_pose(self, roi="skull"):
        A = self.sys.components["anatomy"]
        ref = self.reference[ROIS.index(roi)]
        return [A.cache.get(f"{roi}_{a}", math.nan) - ref[j] for j, a in enumerate(AXES)]

    def fixate(self, s, fraction, k, fixations):
        """Table 7-4 after the last correction: apply the last command (couch step and loop:
        the aligned state), then the moment on the anatomy with couch and pistons held."""
        kind, magnitude = s["fixation"]
        self.sys.propagate_into("couch")
        self.sys.step("couch", k)
        self.solve_loop(k)
        base = self.skull_pose()
        body = self.skull_pose("body") if "body_rx" in self.sys.components["anatomy"].vars else [math.nan] * 6
        records = []  # kept only if both senses succeed, as cradle does
        # Extension is -M_x (x = y cross z: +M_x is flexion); the other two both ways.
        for i, sense in enumerate([-1] if kind == "extension" else [1, -1]):
            m = [0.0, 0.0, 0.0]
            m[MOMENT_AXIS[kind]] = sense * magnitude
            self.set_moment(m)
            loops = self.solve_loop(k + 1 + i)
            forces = [self.sys.components[n].cache["force"] for n in self.members]
            records.append((fraction, kind, sense, m, base, self.skull_pose(), body, forces, loops))
        self.set_moment([0.0, 0.0, 0.0])
        fixations.extend(records)

    def trial(self, s, trial, rows, fixations, estimates, failed_fractions):
        """A trial; with more than one fraction, a fraction in which a plant FMU fails is
        discarded and the patient goes on (as algorithm::run_fractions)."""
        seed = trial_seed(s["seed"], trial)
        offsets = draw_body_offsets(seed, s["sd"], s["fractions"])
        C = self.sys.components
        for fraction, offset in enumerate(offsets):
            try:
                self.fraction(s, seed, fraction, offset, rows, fixations)
            except Exception as e:
                controller = isinstance(e, ComponentError) and e.component == "controller"
                if s["fractions"] == 1 or controller or isinstance(e, PlanningError):
                    raise
                rows[:] = [r for r in rows if r[0] != fraction]
                fixations[:] = [f for f in fixations if f[0] != fraction]
                failed_fractions.append((fraction, str(e)))
                estimates.append((fraction, [float(C["controller"].cache[n]) for n in self.estimates]))
                if len(failed_fractions) == len(offsets):
                    raise
                continue
            estimates.append((fraction, [float(C["controller"].cache[n]) for n in self.estimates]))
        return seed, rows

    def fraction(self, s, seed, fraction, offset, rows, fixations):
        """One fraction of a trial (as algorithm::run_fraction)."""
        C = self.sys.components
        bs = bindings(s, seed, fraction, offset) + member_bindings(s, seed, self.members)
        k = 0  # the plant restarts at t = 0 with its initialisation in each fraction
        self.free_state()
        # The controller first: its reference poses (planned, or its own calculated
        # parameters) are the X-ray's registration reference and the zero of the errors.
        if fraction == 0:
            ctl = C["controller"]
            planned = None
            if self.has_planned:
                try:
                    planned = self.planned_reference(s)
                except Exception as e:
                    raise PlanningError(f"planning the reference pose: {e}") from e
            vals = [(v, t, x) for c, v, t, x, _r in bs if c == "controller" and v in ctl.vars]
            if planned is not None:
                vals += [("use_planned_reference", "b", True)]
                vals += [(f"planned_{r}_{a}", "r", planned[i][j]) for i, r in enumerate(ROIS)
                         for j, a in enumerate(AXES)]
            self.sys.initialise("controller", vals)
            self.controller_step = 0
            if planned is not None:
                self.reference = [list(p) for p in planned]
            else:
                self.reference = [[ctl.fmu.getReal([ctl.vars[f"reference_{r}_{a}"].valueReference])[0]
                                   if f"reference_{r}_{a}" in ctl.vars else 0.0 for a in AXES] for r in ROIS]
        elif "new_fraction" in C["controller"].vars:
            # Between fractions (Sec. 7-4): one controller step with new_fraction true.
            ctl = C["controller"]
            ctl.set("new_fraction", "b", True)
            self.sys.step("controller", self.controller_step)
            self.controller_step += 1
            ctl.set("new_fraction", "b", False)
        for name in self.sys.order:
            if name == "controller":
                continue
            vals = [(v, t, x) for c, v, t, x, _req in bs if c == name and v in C[name].vars]
            if name == "xray":
                vals += [(f"reference_{r}_{a}", "r", self.reference[i][j])
                         for i, r in enumerate(ROIS) for j, a in enumerate(AXES)
                         if f"reference_{r}_{a}" in C["xray"].vars]
            self.sys.initialise(name, vals)
        for it in range(s["iterations"]):
            self.sys.propagate_into("couch")
            self.sys.step("couch", k)
            loops = self.solve_loop(k)
            self.sys.propagate_into("xray")
            self.sys.step("xray", k)
            self.sys.propagate_into("controller")
            self.sys.step("controller", self.controller_step)  # its own clock, across fractions
            self.controller_step += 1
            rois = []
            for r in ROIS:
                if r not in s["rois"]:
                    continue
                ref = self.reference[ROIS.index(r)]
                truth = [C["anatomy"].cache.get(f"{r}_{a}", math.nan) - ref[j] for j, a in enumerate(AXES)]
                meas = [C["xray"].cache.get(f"measured_{r}_{a}", math.nan) - ref[j]
                        for j, a in enumerate(AXES)]
                valid = bool(C["xray"].cache.get(f"valid_{r}", False))
                rois.append((r, truth, meas, valid))
            forces = [C[m].cache["force"] for m in self.members]
            status = C["controller"].cache.get("status")
            margin = C["anatomy"].cache.get("stability_margin")
            rows.append((fraction, it, offset, rois, forces, loops, status, margin))
            k += 1
            if status is not None and int(status) == 5:  # as cradle: TrialFailure::Released
                raise Released(f"released: the controller released every membrane (status 5) at iteration {it}; "
                               "the alignment stops there")
            aligned = all(v and norm3(m[0:3]) <= s["rot_tol"] and norm3(m[3:6]) <= s["trans_tol"]
                          for _r, _t, m, v in rois)
            if s["stop_rule"] == "aligned" and aligned:
                break
        if s["fixation"] is not None:
            try:
                self.fixate(s, fraction, k, fixations)
            except Exception as e:
                raise RuntimeError(f"fixation test: {e}") from e


def norm3(v):
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


def display(p):
    return [math.degrees(p[0]), math.degrees(p[1]), math.degrees(p[2]), p[3] * 1e3, p[4] * 1e3, p[5] * 1e3]


def header(n_forces):
    pose = lambda pre: [f"{pre}{a}_{'deg' if i < 3 else 'mm'}" for i, a in enumerate(AXES)]
    h = ["trial", "seed", "fraction", "iteration", "roi", "status"] + pose("offset_")
    h += ["rotation_error_deg", "translation_error_mm"] + pose("true_") + pose("measured_") + ["valid"]
    h += [f"force_{i}_N" for i in range(1, n_forces + 1)]
    return h + ["mean_force_N", "loop_iterations", "controller_status", "stability_margin"]


def fixation_header(n_forces):
    pose = lambda pre: [f"{pre}{a}_{'deg' if i < 3 else 'mm'}" for i, a in enumerate(AXES)]
    h = ["trial", "seed", "fraction", "status", "moment", "sense", "moment_x_Nm", "moment_y_Nm", "moment_z_Nm"]
    h += pose("skull_change_") + ["rotation_1d_deg", "translation_1d_mm"] + pose("skull_base_")
    return h + [f"force_{i}_N" for i in range(1, n_forces + 1)] + ["loop_iterations"]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--system", required=True)
    ap.add_argument("--scenarios", required=True)
    ap.add_argument("--only", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--fixation-out", help="fixation.csv (scenarios with a fixation moment)")
    ap.add_argument("--estimates-out", help="estimates.csv (the controller's estimated_* per fraction)")
    ap.add_argument("--trials", type=int, help="override the scenario's number of trials")
    ap.add_argument("--timing", action="store_true", help="report the time spent inside the FMUs")
    ap.add_argument("--loop-tolerance", type=float, default=1e-12)
    ap.add_argument("--loop-max-iterations", type=int, default=50)
    a = ap.parse_args(argv)
    s = read_scenario(a.scenarios, a.only)
    if a.trials is not None:
        s["trials"] = a.trials
    t0 = time.perf_counter()
    m = Master(a.system, a.loop_tolerance, a.loop_max_iterations,
               {"couch": s["couch"]} if s["couch"] else None)
    t_load = time.perf_counter() - t0  # reading the .ssd, unpacking, loading, instantiating
    if a.timing:
        m.enable_timing()
    fix_rows, est_rows = [], []
    with open(a.out, "w", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(header(len(m.members)))
        for trial in range(s["trials"]):
            rows, outcome, fixations, estimates, failed_fractions = [], "ok", [], [], []
            try:
                seed, rows = m.trial(s, trial, rows, fixations, estimates, failed_fractions)
            except Exception as e:  # an FMU call failed or the loop did not converge
                seed = trial_seed(s["seed"], trial)
                outcome = f"failed: {e}"
                m.renew()
            for fraction, kind, sense, mom, base, loaded, _body, forces, loops in fixations:
                ch = [x - y for x, y in zip(loaded, base)]
                rot = max(abs(x) for x in ch[0:3])
                tra = max(abs(x) for x in ch[3:6])
                fix_rows.append([trial, seed, fraction, outcome, kind, sense] + [repr(float(x)) for x in mom]
                                + [repr(x) for x in display(ch)] + [repr(math.degrees(rot)), repr(tra * 1e3)]
                                + [repr(x) for x in display(base)] + [repr(x) for x in forces] + [loops])
            for fraction, values in estimates:
                mass = s["head_mass"] * s["head_mass_factor"] ** (fraction / 10.0)
                fstatus = next((f"failed: {m_}" for f_, m_ in failed_fractions if f_ == fraction), "ok")
                est_rows.append([trial, seed, fraction, outcome, repr(s["neck_length_scale"]), repr(mass), fstatus]
                                + [repr(x) for x in values])
            if not rows and outcome != "ok":
                w.writerow([trial, seed, "", "", "", outcome] + [""] * (len(header(len(m.members))) - 6))
            for fraction, it, offset, rois, forces, loops, status, margin in rows:
                for r, truth, meas, valid in rois:
                    w.writerow([trial, seed, fraction, it, r, outcome] + [repr(x) for x in display(offset)]
                               + [repr(math.degrees(norm3(truth[0:3]))), repr(norm3(truth[3:6]) * 1e3)]
                               + [repr(x) for x in display(truth)] + [repr(x) for x in display(meas)]
                               + [int(valid)] + [repr(x) for x in forces]
                               + [repr(sum(forces) / len(forces)) if forces else "nan", loops,
                                  "" if status is None else status,
                                  "" if margin is None else repr(margin)])
    if a.fixation_out and s["fixation"] is not None:
        with open(a.fixation_out, "w", newline="") as f:
            w = csv.writer(f, lineterminator="\n")
            w.writerow(fixation_header(len(m.members)))
            w.writerows(fix_rows)
    if a.estimates_out and (s["fractions"] > 1 or s["parameter_estimation"]):
        with open(a.estimates_out, "w", newline="") as f:
            w = csv.writer(f, lineterminator="\n")
            w.writerow(["trial", "seed", "fraction", "status", "true_neck_length_scale", "true_head_mass_kg",
                        "fraction_status"] + m.estimates)
            w.writerows(est_rows)
    total = time.perf_counter() - t0
    print(f"fmpy master: {s['trials']} trials in {total:.3f} s", file=sys.stderr)
    if a.timing:
        import json
        print("timing: " + json.dumps({"total_s": total, "load_s": t_load, "fmu_s": m.fmu_clock[0],
                                           "trials": s["trials"]}),
              file=sys.stderr)


if __name__ == "__main__":
    main()
