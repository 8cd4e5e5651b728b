"""Excitation signals and experiment designs: seeded, in range, strict about bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.errors import ConfigError
from pipeline.experiments import excitation
from pipeline.experiments.designs import (BUILTIN, PSI_LIMIT_DEG, design_from_mapping, design_yaml, load_design,
                                          plan)


def test_random_trapezoids_shape_range_and_seed():
    a = excitation.random_trapezoids(4000, 0.05, np.random.default_rng(1), -0.5, 0.4)
    b = excitation.random_trapezoids(4000, 0.05, np.random.default_rng(1), -0.5, 0.4)
    c = excitation.random_trapezoids(4000, 0.05, np.random.default_rng(2), -0.5, 0.4)
    assert a.shape == (4000,) and np.array_equal(a, b) and not np.array_equal(a, c)
    assert a.min() >= -0.5 and a.max() <= 0.4
    d = np.diff(a)
    # trapezoids: long flat holds (>= 4 s = 80 samples each) joined by ramps no steeper than
    # the largest jump over the shortest ramp (0.9 rad over 0.5 s = 10 samples)
    assert np.mean(d == 0) > 0.6
    assert np.max(np.abs(d)) <= 0.9 / 10 + 1e-12


def test_classic_signals():
    s = excitation.steps(100, 0.1, [1.0, 2.0], 1.0)
    assert s[:10].tolist() == [1.0] * 10 and s[10:20].tolist() == [2.0] * 10 and s[20] == 1.0
    d = excitation.doublet(50, 0.1, 0.5, 1.0, start_s=1.0, offset=0.1)
    assert d[9] == pytest.approx(0.1) and d[10] == pytest.approx(0.6) and d[20] == pytest.approx(-0.4) and d[30] == pytest.approx(0.1)
    p = excitation.prbs(1000, 0.05, np.random.default_rng(0), -1, 1, 0.5)
    assert set(np.unique(p)) == {-1.0, 1.0}
    m = excitation.multisine(2000, 0.05, np.random.default_rng(0), 0.3, [0.1, 0.3], offset=0.2)
    assert np.max(np.abs(m - 0.2)) == pytest.approx(0.3)


@pytest.mark.parametrize("name", BUILTIN)
def test_builtin_designs_load_and_plan(name):
    design, text = load_design(name)
    assert design.name == name and f"name: {name}" in text
    segs = plan(design, hover_u_m=lambda psi: 0.5)
    assert len(segs) == design.segments
    for seg in segs:
        assert len(seg.psi_ref) == len(seg.phi_ref) == design.samples_per_segment
        assert np.max(np.abs(seg.psi_ref)) <= math.radians(PSI_LIMIT_DEG)
    again = plan(design, hover_u_m=lambda psi: 0.5)
    assert all(np.array_equal(a.psi_ref, b.psi_ref) and np.array_equal(a.phi_ref, b.phi_ref) for a, b in zip(segs, again))
    assert load_design.__name__ and design_from_mapping(__import__("yaml").safe_load(design_yaml(design)), "x") == design


def test_mode_specifics():
    elev, _ = load_design("elevation")
    (seg,) = plan(elev)
    assert seg.mode == 1 and seg.lock_phi == 0.0 and seg.u_fixed == pytest.approx(0.03) and not seg.phi_ref.any()
    az, _ = load_design("azimuth")
    segs = plan(az, hover_u_m=lambda psi: 0.5 + psi)
    assert [round(math.degrees(s.lock_psi)) for s in segs] == [-30, -15, 0, 15]
    assert all(s.mode == 2 and np.all(s.psi_ref == s.lock_psi) for s in segs)
    assert segs[2].u_fixed == pytest.approx(0.5)
    with pytest.raises(ConfigError, match="u_fixed is null"):
        plan(az)


BASE = {"name": "t", "mode": "interactions", "duration_s": 10,
        "psi": {"kind": "trapezoid", "low_deg": -10, "high_deg": 10}}


@pytest.mark.parametrize("patch, pattern", [
    ({"psi": {"kind": "trapezoid", "low_deg": -10, "high_deg": 50}},
     r"t.yaml: psi.high_deg: expected <= 40.0 \(the \+45 deg stop less a 5 deg margin\), got 50"),
    ({"phi": {"kind": "constant", "offset_deg": -125}}, r"phi.offset_deg: expected >= -120.0"),
    ({"psi": {"kind": "trapezoid", "low_deg": -10, "high_deg": 10, "hold": 3}}, r"t.yaml.psi.hold: unknown key"),
    ({"colour": "red"}, r"t.yaml.colour: unknown key"),
    ({"mode": "sideways"}, r"t.yaml.mode: expected one of \['interactions', 'elevation', 'azimuth', 'deployed'\]"),
    ({"duration_s": -1}, r"duration_s: expected > 0, got -1"),
    ({"mode": "azimuth"}, r"lock_psi_deg: expected at least one elevation angle"),
    ({"mode": "azimuth", "lock_psi_deg": [0, 44]}, r"lock_psi_deg\[1\]: expected within \+-40.0, got 44"),
    ({"u_fixed": 1.5}, r"u_fixed: expected an input in \[-1, 1\] MU, got 1.5"),
    ({"psi": {"kind": "steps"}}, r"psi.levels_deg: expected at least one level"),
    ({"excitation": {"u_m": {"kind": "prbs", "amplitude": 0.5}}},
     r"t.yaml: excitation.u_m.amplitude: expected in \(0, 0.3\] MU, got 0.5"),
    ({"excitation": {"u_t": {"kind": "prbs", "amplitude": 0.05, "bit_s": 0.01}}},
     r"excitation.u_t.bit_s: expected >= ts \(0.05 s\), got 0.01"),
    ({"excitation": {"u_t": {"kind": "multisine", "amplitude": 0.05, "freqs_hz": [1, 12]}}},
     r"excitation.u_t.freqs_hz\[1\]: expected in \(0, 10\) Hz \(below Nyquist\), got 12"),
    ({"excitation": {"u_m": {"kind": "chirp"}}}, r"t.yaml.excitation.u_m.kind: expected one of"),
    ({"mode": "deployed", "excitation": {"u_m": {"kind": "prbs", "amplitude": 0.05}}},
     r"excitation.u_m.kind: expected none in a deployed design"),
])
def test_bad_designs_name_the_field(patch, pattern):
    with pytest.raises(ConfigError, match=pattern):
        design_from_mapping({**BASE, **patch}, "t.yaml")


def test_design_file_errors(tmp_path):
    with pytest.raises(ConfigError, match=r"nope.yaml: no such design file \(built-in designs: interactions"):
        load_design(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [\n")
    with pytest.raises(ConfigError, match="bad.yaml: not valid YAML"):
        load_design(bad)


def test_input_excitation_is_seeded_bounded_and_per_segment():
    """The excitation of a design: one (n, 2) array per segment, +-amplitude PRBS holding each bit
    for bit_s, the same for the same seed, another for another segment; none without it."""
    design = design_from_mapping({**BASE, "mode": "azimuth", "lock_psi_deg": [0, 10], "u_fixed": 0.5,
                                  "excitation": {"u_t": {"kind": "prbs", "amplitude": 0.05, "bit_s": 0.2}}}, "t.yaml")
    a, b = plan(design), plan(design)
    assert all(s.excitation.shape == (200, 2) for s in a)
    assert np.array_equal(a[0].excitation, b[0].excitation) and not np.array_equal(a[0].excitation, a[1].excitation)
    e = a[0].excitation
    assert np.all(e[:, 0] == 0) and set(np.unique(e[:, 1])) == {-0.05, 0.05}
    assert np.all(e[::4, 1] == e[3::4, 1])  # a bit of 0.2 s holds 4 samples
    ms = design_from_mapping({**BASE, "excitation": {"u_m": {"kind": "multisine", "amplitude": 0.1,
                                                             "freqs_hz": [0.5, 1.0, 2.0]}}}, "t.yaml")
    e = plan(ms)[0].excitation
    assert np.max(np.abs(e[:, 0])) == pytest.approx(0.1) and np.all(e[:, 1] == 0)
    assert plan(design_from_mapping(BASE, "t.yaml"))[0].excitation is None
    for name in BUILTIN:  # the built-in identification experiments carry one (docs/identification.md)
        assert load_design(name)[0].excitation.active
