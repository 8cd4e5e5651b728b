"""Every bad params value is one ConfigError naming its key, and the writing stages write nothing.

For every section class (``SECTION: ClassVar``) the test walks params.yaml's section with the
class's type hints down to every value (nested dataclasses, ``sizes`` per profile, list items) and
puts a bad value there in a copy of params.yaml: a wrong type everywhere (an unknown string for a
``Literal``), and for numbers NaN, +-inf and negatives everywhere, zero and huge values wherever
:data:`ZERO_OK` / :data:`HUGE_OK` do not say they are fine. :func:`pipeline.config.load_section`
must raise a one-line :class:`ConfigError` that names the file and the value's path
(``params.yaml: generate.sizes.quick.logs: ...``; an item of a list may be named by its list,
``split.ratios``, when the check is about the whole list). The ``generate`` and ``record`` stages
given such params (or designs that cannot be loaded, collide, or get fewer than 2 samples) return 1
and leave no output folder and no ``.part`` file.
"""

from __future__ import annotations

import copy
import dataclasses
import fnmatch
import math
import types
import typing
from pathlib import Path
from typing import Any, Literal

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.config import load_section
from pipeline.errors import ConfigError
from test_config import _section_classes

REPO = Path(__file__).resolve().parents[1]
BASE = yaml.safe_load((REPO / "params.yaml").read_text(encoding="utf-8"))
CLASSES = _section_classes()

#: Numbers for which zero is a good value (a seed, a noise-free generator, no interpolation, ...).
ZERO_OK = {"generate.seed", "generate.noise_std_deg[*]", "record.seed", "ingest.max_interp_samples",
           "ingest.encoder_tol_counts", "split.seed", "split.guard_s", "tune.seed", "tune.error_weight",
           "tune.complexity_weight", "train.seed", "identify.seed", "identify.spread", "identify.burn_in_s", "validate.burn_in_s",
           "design.grid[*]", "design.u_low[*]", "design.u_high[*]", "design.polynomial.*.extra",
           "design.polynomial.cancel_tol", "design.lqi.q[*]", "design.mpc.q[*]", "design.mpc.r[*]",
           "design.mpc.r_du[*]", "design.mpc.ki[*]", "design.black_box.mpc.ki[*]", "design.evaluate.seed", "design.evaluate.psi_range[*]",
           "design.evaluate.phi_range[*]", "design.evaluate.noise_std[*]", "design.delay_samples",
           "design.evaluate.settle_s", "design.evaluate.liftoff_s", "deploy.seed", "identify.input_delay", "train.input_delay",
           "design.black_box.lqi.q[*]", "design.black_box.mpc.q[*]", "design.black_box.mpc.r[*]",
           "design.black_box.mpc.r_du[*]", "design.polynomial.*.rate_ff", "design.black_box.polynomial.*.extra",
           "design.black_box.polynomial.*.rate_ff", "design.black_box.polynomial.cancel_tol"}
#: Numbers that may be negative (an elevation, an input bound): only a huge negative must be refused.
NEGATIVE_OK = {"design.grid[*]", "design.u_low[*]", "design.u_high[*]", "design.evaluate.psi_range[*]",
               "design.evaluate.phi_range[*]", "design.polynomial.*.rate_ff", "design.black_box.polynomial.*.rate_ff"}
#: Numbers without an upper bound (a huge value is odd, but nothing breaks on it).
HUGE_OK = {"logs.flush_interval_s", "logs.fsync_interval_s", "ingest.max_interp_samples", "ingest.encoder_tol_counts",
           "reconstruct.q_std[*]", "reconstruct.r_std[*]", "reconstruct.p0_std[*]", "reconstruct.r_std_rig[*]",
           "split.block_s", "tune.n_step", "tune.stride", "tune.window", "tune.batch_size", "tune.lr",
           "tune.chunk_size", "tune.error_weight", "tune.complexity_weight", "tune.halving.min_epochs",
           "tune.halving.eta", "tune.workers", "tune.threads", "tune.sizes.*.max_pairs", "train.lr_pretrain",
           "train.lr_finetune", "train.batch_size", "train.patience", "train.window", "train.threads",
           "train.prior_std", "train.sizes.*.epochs_pretrain", "train.sizes.*.epochs_finetune", "validate.n_step",
           "validate.stride", "identify.stride", "identify.sizes.*.windows", "identify.sizes.*.max_nfev"}


@dataclasses.dataclass(frozen=True)
class Node:
    """One value of params.yaml: its path (``("generate", "sizes", "quick", "logs")``; list items
    are ints) and its declared type."""

    path: tuple[str | int, ...]
    tp: Any

    @property
    def name(self) -> str:
        return "".join(f"[{p}]" if isinstance(p, int) else (p if i == 0 else f".{p}") for i, p in enumerate(self.path))

    @property
    def names(self) -> tuple[str, ...]:
        """The names an error about this value may give: its path, or its list's path for an item."""
        own = (self.name,)
        return own + (Node(self.path[:-1], None).name,) if isinstance(self.path[-1], int) else own

    def matches(self, patterns: set[str]) -> bool:
        pattern_of = "".join("[*]" if isinstance(p, int) else (p if i == 0 else f".{p}") for i, p in enumerate(self.path))
        return any(fnmatch.fnmatchcase(self.name, pat) or pattern_of == pat for pat in patterns)


def _base(tp: Any) -> tuple[Any, bool]:
    """``X`` of ``X | None`` and whether None is allowed."""
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        return (args[0] if len(args) == 1 else tp), True
    return tp, False


def _walk(tp: Any, value: Any, path: tuple) -> list[Node]:
    nodes = [Node(path, tp)]
    tp, _ = _base(tp)
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if dataclasses.is_dataclass(tp):
        hints = typing.get_type_hints(tp)
        for f in dataclasses.fields(tp):
            if isinstance(value, dict) and f.name in value:
                nodes += _walk(hints[f.name], value[f.name], (*path, f.name))
    elif origin is dict and isinstance(value, dict) and args[1] is not Any:
        for key, item in value.items():
            nodes += _walk(args[1], item, (*path, key))
    elif origin in (tuple, list) and isinstance(value, list):
        for i, item in enumerate(value):
            item_tp = args[0] if (origin is list or args[-1] is Ellipsis) else args[i]
            nodes += _walk(item_tp, item, (*path, i))
    return nodes


NODES = [n for name, cls in sorted(CLASSES.items()) if name in BASE for n in _walk(cls, BASE[name], (name,))[1:]]
NUMERIC = [n for n in NODES if _base(n.tp)[0] in (int, float)]


def _wrong_types(tp: Any) -> list[Any]:
    tp, _ = _base(tp)
    if typing.get_origin(tp) is Literal or typing.get_origin(tp) in (typing.Union, types.UnionType):
        return ["__no_such_choice__", 3]
    if tp is bool:
        return ["yes", 1, [True]]
    if tp is int:
        return ["abc", 1.5, True, [1], {"a": 1}]
    if tp is float:
        return ["abc", True, [1.0], {"a": 1}]
    if tp is str:
        return [3, 1.5, [1], {"a": 1}]
    if typing.get_origin(tp) in (tuple, list):
        return ["abc", 3, {"a": 1}]
    return ["abc", 3, [1]]  # dict or dataclass: a mapping is expected


def _bad_numbers(node: Node) -> dict[str, list[Any]]:
    """The number kinds that must be refused at ``node``, with a representative of each."""
    bad = {"nan": [math.nan], "inf": [math.inf, -math.inf],
           "negative": [-1e300] if node.matches(NEGATIVE_OK) else [-1, -0.5, -1e300]}
    if not node.matches(ZERO_OK):
        bad["zero"] = [0]
    if not node.matches(HUGE_OK):
        bad["huge"] = [10**30, 1e300]
    return bad


def _put(data: dict, path: tuple, value: Any) -> dict:
    target = data
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value
    return data


def _write(path: Path, data: dict, sections: tuple[str, ...]) -> None:
    """params.yaml with only ``sections`` (and the profile): the others are not read, and parsing
    the whole file for every example would cost most of the test's time."""
    kept = {k: v for k, v in data.items() if k in (*sections, "profile")}
    path.write_text(yaml.dump(kept, Dumper=getattr(yaml, "CSafeDumper", yaml.SafeDumper), sort_keys=False),
                    encoding="utf-8")


def _check_refused(tmp: Path, node: Node, value: Any) -> str:
    p = tmp / "params.yaml"
    _write(p, _put(copy.deepcopy(BASE), node.path, value), (node.path[0],))
    with pytest.raises(ConfigError) as exc:
        load_section(p, CLASSES[node.path[0]])
    message = str(exc.value)
    assert "\n" not in message, message
    assert message.startswith(f"{p}: "), message
    assert any(f"{name}:" in message or f"{name}[" in message for name in node.names), \
        f"{node.name} = {value!r}: the message does not name the key: {message}"
    return message


def test_the_walk_reaches_every_section_and_nested_values():
    names = {n.name for n in NODES}
    assert {n.path[0] for n in NODES} == set(CLASSES)
    for expected in ("generate.sizes.quick.logs", "generate.noise_std_deg[1]", "record.sizes.paper.duration_s.azimuth",
                     "tune.halving.eta", "tune.sizes.standard.epoch_scale", "train.sizes.quick.epochs_finetune",
                     "reconstruct.q_std[5]", "split.ratios[2]", "logs.fsync_interval_s", "validate.stride"):
        assert expected in names


def test_the_repository_params_load(tmp_path):
    p = tmp_path / "params.yaml"
    p.write_text(yaml.safe_dump(BASE, sort_keys=False), encoding="utf-8")
    for cls in CLASSES.values():
        load_section(p, cls)


def test_every_number_out_of_range_names_its_key(tmp_path):
    """The whole grid once: every numeric value x every kind that must be refused there."""
    tried = 0
    for node in NUMERIC:
        for values in _bad_numbers(node).values():
            for value in values:
                _check_refused(tmp_path, node, value)
                tried += 1
    assert tried >= 4 * len(NUMERIC)  # nan, +-inf and a negative at least, everywhere


def test_every_wrong_type_names_its_key(tmp_path):
    for node in NODES:
        for value in _wrong_types(node.tp):
            _check_refused(tmp_path, node, value)


def _random_bad_value(node: Node) -> st.SearchStrategy:
    tp = _base(node.tp)[0]
    choices = [st.sampled_from(_wrong_types(node.tp))]
    if tp in (int, float):
        bad = _bad_numbers(node)
        ints = tp is int
        if node.matches(NEGATIVE_OK):  # only a huge negative is out of range there
            choices.append(st.integers(max_value=-10**10) if ints else st.floats(max_value=-1e10, allow_infinity=True))
        else:
            choices.append(st.integers(max_value=-1) if ints else st.floats(max_value=-1e-9, allow_infinity=True))
        choices.append(st.sampled_from([math.nan, math.inf, -math.inf]))
        if "zero" in bad:
            choices.append(st.just(0 if ints else 0.0))
        if "huge" in bad:
            choices.append(st.integers(min_value=10**10, max_value=10**40) if ints
                           else st.floats(min_value=1e10, allow_infinity=False))
    return st.one_of(choices)


@st.composite
def _bad_params(draw) -> tuple[Node, Any]:
    node = draw(st.sampled_from(NODES))
    return node, draw(_random_bad_value(node))


@settings(max_examples=300, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(_bad_params())
def test_random_bad_values_name_their_key(tmp_path_factory, case):
    node, value = case
    _check_refused(tmp_path_factory.mktemp("p", numbered=True), node, value)


# --- the stages that write logs ---------------------------------------------------------------

STAGE_SECTIONS = {"generate": ("generate", "logs"), "record": ("record", "rig", "logs")}


def _quick(data: dict) -> dict:
    """Tiny sizes, so that params that were wrongly let through would still end soon."""
    data["profile"] = "quick"
    for profile in data["generate"]["sizes"]:
        data["generate"]["sizes"][profile] = {"logs": 1, "duration_s": 2}
    for profile in data["record"]["sizes"]:
        data["record"]["sizes"][profile] = {"duration_s": {"interactions": 2, "elevation": 2, "azimuth": 2}}
    return data


def _run_stage(tmp: Path, stage: str, data: dict, capsys) -> str:
    from pipeline.stages import generate, record

    p, out = tmp / "params.yaml", tmp / "out"
    _write(p, data, STAGE_SECTIONS[stage])
    rc = {"generate": generate, "record": record}[stage].main([str(p), str(out)])
    err = capsys.readouterr().err
    assert rc == 1, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"{stage}: error: {p}: "), err
    assert not out.exists() or not any(out.iterdir()), f"{stage} wrote {sorted(out.iterdir())}"
    left = [f for f in tmp.rglob("*") if f != out and f.name not in ("params.yaml", "truth.yaml")]
    assert not left, f"{stage} left {left}"  # no .part, no temporary
    return lines[0]


@st.composite
def _bad_stage_params(draw) -> tuple[str, Node, Any]:
    stage = draw(st.sampled_from(sorted(STAGE_SECTIONS)))
    node = draw(st.sampled_from([n for n in NODES if n.path[0] in STAGE_SECTIONS[stage]]))
    return stage, node, draw(_random_bad_value(node))


@settings(max_examples=120, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(_bad_stage_params())
def test_stages_with_bad_params_write_nothing(tmp_path_factory, capsys, case):
    stage, node, value = case
    data = _put(_quick(copy.deepcopy(BASE)), node.path, value)
    line = _run_stage(tmp_path_factory.mktemp("s", numbered=True), stage, data, capsys)
    assert any(name in line for name in node.names), line


@pytest.mark.parametrize("stage, edit, names", [
    ("generate", lambda d: d["generate"].update(designs=["interactions", "no_such_design"]),
     "generate.designs[1]: no_such_design: no such design file"),
    ("generate", lambda d: d["generate"].update(designs=["elevation", "elevation"]), "generate.designs[1]: expected"),
    ("generate", lambda d: d["generate"].update(designs=[]), "generate.designs: expected at least one"),
    ("generate", lambda d: d["generate"]["sizes"].update(quick={"logs": 1, "duration_s": 0.01}),
     "generate.sizes.quick.duration_s: expected at least 2 samples"),
    ("generate", lambda d: d["generate"]["sizes"].update(quick={"logs": 0, "duration_s": 2}),
     "generate.sizes.quick.logs: expected an integer in [1, 1000], got 0"),
    ("generate", lambda d: d["generate"].update(counts_per_rev=0), "generate.counts_per_rev: expected"),
    ("generate", lambda d: d["logs"].update(chunk_size=10), "logs.chunk_size: expected >= 1024 bytes"),
    ("record", lambda d: d["record"].update(experiments=["azimuth", "nope.yaml"]),
     "record.experiments[1]: nope.yaml: no such design file"),
    ("record", lambda d: d["record"].update(experiments=["azimuth", "azimuth"]), "record.experiments[1]: expected"),
    ("record", lambda d: d["record"]["sizes"]["quick"]["duration_s"].update(elevation=-1),
     "record.sizes.quick.duration_s.elevation: expected"),
    ("record", lambda d: d["record"]["sizes"]["quick"]["duration_s"].pop("elevation"),
     "record.sizes.quick.duration_s: no duration for 'elevation'"),
    ("record", lambda d: d["record"]["sizes"]["quick"]["duration_s"].update(elevation=0.04),
     "record.sizes.quick.duration_s.elevation: expected at least 2 samples"),
    ("record", lambda d: d["rig"].update(truth="missing.yaml"), "rig.truth: no such file 'missing.yaml'"),
])
def test_stage_checks_needing_files_come_before_any_output(tmp_path, capsys, stage, edit, names):
    data = _quick(copy.deepcopy(BASE))
    edit(data)
    assert names in _run_stage(tmp_path, stage, data, capsys)


def test_record_reads_the_truth_file_before_any_output(tmp_path, capsys):
    (tmp_path / "truth.yaml").write_text("no_such_parameter: 1\n", encoding="utf-8")
    data = _quick(copy.deepcopy(BASE))
    data["rig"]["truth"] = str(tmp_path / "truth.yaml")
    line = _run_stage(tmp_path, "record", data, capsys)
    assert "rig.truth: " in line and "no_such_parameter" in line
