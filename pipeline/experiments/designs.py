"""Experiment designs: YAML files -> validated, seeded plans of reference trajectories.

A design names the experiment's mode, duration, sampling period, seed and the reference signal
of each axis (:class:`SignalSpec`, angles in degrees in the file, rad everywhere after
:func:`plan`). The seed paper's three experiments (000, section 3, submodule A2) ship as the
built-in designs ``interactions``, ``elevation`` and ``azimuth`` (``pipeline/experiments/designs/``):

- ``interactions`` — both axes controlled, random trapezoids on both (captures the coupling);
- ``elevation`` — azimuth locked, constant tail input ``u_fixed`` (u_T0), elevation tracked;
- ``azimuth`` — elevation locked, constant main input ``u_fixed`` (u_M0; null = the hover
  input at the lock angle), azimuth tracked; repeated at each angle of ``lock_psi_deg`` because
  the azimuth dynamics depend on the elevation.

A design may add an input **excitation** (:class:`InputExcitation`): a seeded PRBS or multisine
in MU on each rotor input, added on the device to the data-collection controller's output
(protocol 7.10). The controller alone feeds back what it measures, so in a closed-loop record the
input is a function of the output and the motor lag and the torque scale hardly separate
(docs/identification.md); the excitation is the part of the input that the loop did not choose.

A design of mode ``deployed`` has the references of ``interactions`` (both axes free) and no
data-collection controller: the controller image uploaded with ``rigtwin deploy`` runs on the
device (protocol mode 4).

:func:`load_design` rejects unknown keys and out-of-range values with the field's path
(``interactions.yaml: psi.high_deg: expected <= 40.0 (the +45 deg stop less a 5 deg margin),
got 50.0``). :func:`plan` turns a design into :class:`Segment` s, deterministically for its seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Literal

import numpy as np
import yaml

from pipeline.config import from_mapping
from pipeline.errors import ConfigError
from pipeline.experiments import excitation

__all__ = ["SignalSpec", "InputSignal", "InputExcitation", "Design", "Segment", "MODES", "BUILTIN", "PSI_LIMIT_DEG", "PHI_LIMIT_DEG",
           "load_design", "design_from_mapping", "plan", "design_yaml"]

#: Protocol mode numbers (docs/protocol.md, StartExperiment.mode).
MODES = {"interactions": 0, "elevation": 1, "azimuth": 2, "deployed": 4}
BUILTIN = ("interactions", "elevation", "azimuth")
#: Safe reference limits: the mechanical stops (+-45 deg, +-130 deg) less a 5 / 10 deg margin.
PSI_LIMIT_DEG = 40.0
PHI_LIMIT_DEG = 120.0
#: The largest input excitation a design may ask for [MU] (a tenth of u_m's range is plenty).
MAX_EXCITATION_MU = 0.3

Kind = Literal["trapezoid", "steps", "doublet", "prbs", "multisine", "constant"]


@dataclass(frozen=True)
class SignalSpec:
    """One axis's reference signal (angles in degrees)."""

    kind: Kind = "constant"
    low_deg: float = 0.0  # trapezoid, prbs
    high_deg: float = 0.0
    hold_s: tuple[float, float] = (4.0, 12.0)  # trapezoid
    ramp_s: tuple[float, float] = (0.5, 3.0)
    levels_deg: tuple[float, ...] = ()  # steps
    period_s: float = 10.0
    amplitude_deg: float = 0.0  # doublet, multisine
    width_s: float = 2.0  # doublet
    start_s: float = 1.0
    offset_deg: float = 0.0  # doublet, multisine, constant
    bit_s: float = 2.0  # prbs
    freqs_hz: tuple[float, ...] = ()  # multisine

    def extent_deg(self) -> tuple[float, float]:
        """The smallest and largest value the signal can take."""
        if self.kind in ("trapezoid", "prbs"):
            return self.low_deg, self.high_deg
        if self.kind == "steps":
            return (min(self.levels_deg), max(self.levels_deg)) if self.levels_deg else (0.0, 0.0)
        if self.kind in ("doublet", "multisine"):
            a = abs(self.amplitude_deg)
            return self.offset_deg - a, self.offset_deg + a
        return self.offset_deg, self.offset_deg

    def generate(self, n: int, ts: float, rng: np.random.Generator) -> np.ndarray:
        """``n`` samples in rad."""
        r = math.radians
        if self.kind == "trapezoid":
            return excitation.random_trapezoids(n, ts, rng, r(self.low_deg), r(self.high_deg), self.hold_s, self.ramp_s)
        if self.kind == "steps":
            return excitation.steps(n, ts, [r(v) for v in self.levels_deg], self.period_s)
        if self.kind == "doublet":
            return excitation.doublet(n, ts, r(self.amplitude_deg), self.width_s, self.start_s, r(self.offset_deg))
        if self.kind == "prbs":
            return excitation.prbs(n, ts, rng, r(self.low_deg), r(self.high_deg), self.bit_s)
        if self.kind == "multisine":
            return excitation.multisine(n, ts, rng, r(self.amplitude_deg), list(self.freqs_hz), r(self.offset_deg))
        return excitation.constant(n, r(self.offset_deg))


@dataclass(frozen=True)
class InputSignal:
    """An offset on one rotor input [MU]: ``none``; ``prbs``: +-``amplitude``, a random bit every
    ``bit_s``; ``multisine``: peak ``amplitude``, random phases at ``freqs_hz``."""

    kind: Literal["none", "prbs", "multisine"] = "none"
    amplitude: float = 0.0
    bit_s: float = 0.1
    freqs_hz: tuple[float, ...] = ()

    def generate(self, n: int, ts: float, rng: np.random.Generator) -> np.ndarray:
        """``n`` samples in MU."""
        if self.kind == "prbs":
            return excitation.prbs(n, ts, rng, -self.amplitude, self.amplitude, self.bit_s)
        if self.kind == "multisine":
            return excitation.multisine(n, ts, rng, self.amplitude, list(self.freqs_hz))
        return np.zeros(n)


@dataclass(frozen=True)
class InputExcitation:
    """The input excitation of an identification experiment (module docstring)."""

    u_m: InputSignal = field(default_factory=InputSignal)
    u_t: InputSignal = field(default_factory=InputSignal)

    @property
    def active(self) -> bool:
        return self.u_m.kind != "none" or self.u_t.kind != "none"


@dataclass(frozen=True)
class Design:
    """An experiment design (see the module docstring)."""

    name: str
    mode: Literal["interactions", "elevation", "azimuth", "deployed"]
    duration_s: float
    ts: float = 0.05
    seed: int = 0
    psi: SignalSpec = field(default_factory=SignalSpec)
    phi: SignalSpec = field(default_factory=SignalSpec)
    u_fixed: float | None = None  # u_T0 (elevation mode) or u_M0 (azimuth mode), MU
    lock_psi_deg: tuple[float, ...] = ()  # azimuth mode: the elevation angles to repeat at
    excitation: InputExcitation = field(default_factory=InputExcitation)
    description: str = ""

    @property
    def segments(self) -> int:
        return len(self.lock_psi_deg) if self.mode == "azimuth" else 1

    @property
    def samples_per_segment(self) -> int:
        return int(round(self.duration_s / self.ts))

    @property
    def total_duration_s(self) -> float:
        return self.duration_s * self.segments


@dataclass(frozen=True)
class Segment:
    """One continuous run of a design on the rig (angles in rad, inputs in MU)."""

    index: int
    mode: int  # MODES value
    psi_ref: np.ndarray
    phi_ref: np.ndarray
    lock_psi: float | None  # the elevation is locked at this angle (azimuth mode)
    lock_phi: float | None  # the azimuth is locked at this angle (elevation mode)
    u_fixed: float | None
    #: (n, 2) input offsets [MU] added to the controller's (u_m, u_t); None: no excitation
    excitation: np.ndarray | None = None


def _check(design: Design, where: str) -> None:
    def bad(path: str, expected: str, got: object) -> ConfigError:
        return ConfigError(f"{where}: {path}: expected {expected}, got {got!r}")

    if not design.duration_s > 0:
        raise bad("duration_s", "> 0", design.duration_s)
    if not 0 < design.ts <= 1.0:
        raise bad("ts", "a sampling period in (0, 1] s", design.ts)
    if design.samples_per_segment < 2:
        raise bad("duration_s", f">= 2 samples of ts={design.ts}", design.duration_s)
    for axis, limit, stop in (("psi", PSI_LIMIT_DEG, 45), ("phi", PHI_LIMIT_DEG, 130)):
        spec: SignalSpec = getattr(design, axis)
        lo, hi = spec.extent_deg()
        margin = stop - limit
        if hi > limit:
            field_ = {"trapezoid": "high_deg", "prbs": "high_deg", "steps": "levels_deg"}.get(spec.kind, "offset_deg")
            raise bad(f"{axis}.{field_}", f"<= {limit} (the +{stop} deg stop less a {margin:g} deg margin)", hi)
        if lo < -limit:
            field_ = {"trapezoid": "low_deg", "prbs": "low_deg", "steps": "levels_deg"}.get(spec.kind, "offset_deg")
            raise bad(f"{axis}.{field_}", f">= {-limit} (the -{stop} deg stop less a {margin:g} deg margin)", lo)
        if spec.kind in ("trapezoid", "prbs") and spec.low_deg > spec.high_deg:
            raise bad(f"{axis}.low_deg", f"<= {axis}.high_deg ({spec.high_deg})", spec.low_deg)
        if spec.kind == "steps" and not spec.levels_deg:
            raise bad(f"{axis}.levels_deg", "at least one level", spec.levels_deg)
        if spec.kind == "multisine" and not spec.freqs_hz:
            raise bad(f"{axis}.freqs_hz", "at least one frequency", spec.freqs_hz)
        for name in ("hold_s", "ramp_s"):
            a, b = getattr(spec, name)
            if not 0 < a <= b:
                raise bad(f"{axis}.{name}", "0 < min <= max", [a, b])
    for name in ("u_m", "u_t"):
        sig: InputSignal = getattr(design.excitation, name)
        at = f"excitation.{name}"
        if sig.kind == "none":
            continue
        if design.mode == "deployed":
            raise bad(f"{at}.kind", "none in a deployed design (the excitation is added to the data-collection "
                      "controller's output)", sig.kind)
        if not (math.isfinite(sig.amplitude) and 0 < sig.amplitude <= MAX_EXCITATION_MU):
            raise bad(f"{at}.amplitude", f"in (0, {MAX_EXCITATION_MU}] MU", sig.amplitude)
        if sig.kind == "prbs" and not (math.isfinite(sig.bit_s) and design.ts <= sig.bit_s):
            raise bad(f"{at}.bit_s", f">= ts ({design.ts:g} s)", sig.bit_s)
        if sig.kind == "multisine":
            if not sig.freqs_hz:
                raise bad(f"{at}.freqs_hz", "at least one frequency", sig.freqs_hz)
            nyquist = 0.5 / design.ts
            for i, fr in enumerate(sig.freqs_hz):
                if not (math.isfinite(fr) and 0 < fr < nyquist):
                    raise bad(f"{at}.freqs_hz[{i}]", f"in (0, {nyquist:g}) Hz (below Nyquist)", fr)
    if design.mode == "azimuth":
        if not design.lock_psi_deg:
            raise bad("lock_psi_deg", "at least one elevation angle for the azimuth experiment", design.lock_psi_deg)
        for i, a in enumerate(design.lock_psi_deg):
            if abs(a) > PSI_LIMIT_DEG:
                raise bad(f"lock_psi_deg[{i}]", f"within +-{PSI_LIMIT_DEG}", a)
        if design.u_fixed is not None and not 0.0 <= design.u_fixed <= 1.0:
            raise bad("u_fixed", "a main-rotor input u_M0 in [0, 1] MU", design.u_fixed)
    elif design.u_fixed is not None and not -1.0 <= design.u_fixed <= 1.0:
        raise bad("u_fixed", "an input in [-1, 1] MU", design.u_fixed)


def design_from_mapping(data: dict, where: str) -> Design:
    """A validated :class:`Design` from a parsed YAML mapping; errors name ``where`` and the key."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping, got {type(data).__name__}")
    design = from_mapping(Design, data, where)
    _check(design, where)
    return design


def load_design(name_or_path: str | Path) -> tuple[Design, str]:
    """A built-in design by name, or a design YAML file; returns (design, its YAML text)."""
    text: str
    where: str
    if str(name_or_path) in BUILTIN:
        where = f"{name_or_path}.yaml"
        text = resources.files("pipeline.experiments").joinpath("designs", where).read_text(encoding="utf-8")
    else:
        path = Path(name_or_path)
        where = str(path)
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise ConfigError(
                f"{where}: no such design file (built-in designs: {', '.join(BUILTIN)})"
            ) from None
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(f"{where}: cannot read the design: {exc}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{where}: not valid YAML: {exc}") from None
    return design_from_mapping(data, where), text


def design_yaml(design: Design) -> str:
    """The design as YAML that :func:`load_design` reads back to an equal design."""
    import dataclasses

    def plain(obj: object) -> object:
        if dataclasses.is_dataclass(obj):
            return {f.name: plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
        if isinstance(obj, tuple):
            return [plain(v) for v in obj]
        return obj

    return yaml.safe_dump(plain(design), sort_keys=False)


def plan(design: Design, hover_u_m: callable | None = None) -> list[Segment]:
    """The design's segments with their reference trajectories (rad), seeded by ``design.seed``.

    ``hover_u_m(psi)`` gives u_M0 for an azimuth segment whose ``u_fixed`` is null (the plant's
    equilibrium input at the lock angle); without it such a design is an error.
    """
    n = design.samples_per_segment
    out = []
    for i in range(design.segments):
        rng_psi = np.random.default_rng([design.seed, i, 0])
        rng_phi = np.random.default_rng([design.seed, i, 1])
        exc = None
        if design.excitation.active:
            exc = np.stack([design.excitation.u_m.generate(n, design.ts, np.random.default_rng([design.seed, i, 2])),
                            design.excitation.u_t.generate(n, design.ts, np.random.default_rng([design.seed, i, 3]))],
                           axis=1)
        mode = MODES[design.mode]
        lock_psi = lock_phi = None
        u_fixed = design.u_fixed
        if design.mode == "elevation":
            lock_phi = 0.0
            psi_ref, phi_ref = design.psi.generate(n, design.ts, rng_psi), np.zeros(n)
        elif design.mode == "azimuth":
            lock_psi = math.radians(design.lock_psi_deg[i])
            psi_ref, phi_ref = np.full(n, lock_psi), design.phi.generate(n, design.ts, rng_phi)
            if u_fixed is None:
                if hover_u_m is None:
                    raise ConfigError(f"design {design.name}: u_fixed is null and no plant gives the hover input")
                u_fixed = float(hover_u_m(lock_psi))
        else:
            psi_ref = design.psi.generate(n, design.ts, rng_psi)
            phi_ref = design.phi.generate(n, design.ts, rng_phi)
        out.append(Segment(i, mode, psi_ref, phi_ref, lock_psi, lock_phi, u_fixed, exc))
    return out
