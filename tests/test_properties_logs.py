"""Damaged logs: every read either succeeds or raises a RigtwinError, and never hangs.

Real files — a few of the conformance corpus (tests/fixtures/mcap/conformance: chunked and not,
indexed and not, attachments, metadata, padding), a ROS 2 bag, and logs of the project's own
writer (zstd, lz4 and uncompressed chunks, several per file) — are cut at a random byte and/or get
random bit flips (hypothesis, derandomized: the same examples on every run), then go through
:func:`~pipeline.logs.reader.read_log`, :func:`~pipeline.logs.info.log_info` with ``check=True``,
:func:`~pipeline.logs.export.export_parquet` (corrupt chunks raise), :func:`~pipeline.logs.export.export_log`
(corrupt chunks skipped) and :func:`~pipeline.logs.recovery.recover`. Each
call must return or raise a :class:`~pipeline.errors.RigtwinError` (an ``IndexError``,
``struct.error``, zstd error or ``MemoryError`` is a bug), within :data:`TIMEOUT_S` (``SIGALRM``).
"""

from __future__ import annotations

import itertools
import shutil
import signal
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from helpers import write_example
from pipeline.errors import RigtwinError
from pipeline.logs.export import export_log, export_parquet
from pipeline.logs.info import log_info
from pipeline.logs.reader import read_log
from pipeline.logs.recovery import recover

FIXTURES = Path(__file__).parent / "fixtures" / "mcap"
CORPUS = [
    "conformance/TenMessages/TenMessages-ch-chx-mx-pad-rch-rsh-st-sum.mcap",
    "conformance/TenMessages/TenMessages-ch-mx-st.mcap",
    "conformance/TenMessages/TenMessages-pad-rch-rsh-st-sum.mcap",
    "conformance/OneAttachment/OneAttachment-ax-pad-st-sum.mcap",
    "conformance/OneMetadata/OneMetadata-mdx-pad-st-sum.mcap",
    "conformance/OneSchemalessMessage/OneSchemalessMessage-ch-chx-mx-st-sum.mcap",
    "real/ros2+rosbag2/rosbag2_transport/test/resources/mcap/test_bag_for_seek/test_bag_for_seek_0.mcap",
]
TIMEOUT_S = 10
EXAMPLES = 60  # per function: keeps the file well under a minute on two slow cores


class Looped(BaseException):
    """A call ran past TIMEOUT_S (a BaseException: no ``except Exception`` swallows it)."""


@pytest.fixture(scope="module")
def bases(tmp_path_factory) -> dict[str, bytes]:
    """name -> bytes of every intact input."""
    out = {name: (FIXTURES / name).read_bytes() for name in CORPUS}
    folder = tmp_path_factory.mktemp("own")
    for compression in ("zstd", "lz4", "none"):
        path = folder / f"own-{compression}.mcap"
        write_example(path, 40, chunk_size=700, compression=compression, seed=3, events_every=5)
        out[path.name] = path.read_bytes()
    return out


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("damaged")


@st.composite
def damage(draw, bases: dict[str, bytes]) -> tuple[str, bytes, str]:
    """(input name, damaged bytes, what was done) — a cut, bit flips, or both."""
    name = draw(st.sampled_from(sorted(bases)))
    data = bytearray(bases[name])
    what = []
    if draw(st.booleans()):
        flips = draw(st.lists(st.tuples(st.integers(8, len(data) - 1), st.integers(0, 7)), min_size=1, max_size=4))
        for pos, bit in flips:
            data[pos] ^= 1 << bit
        what.append(f"flips {flips}")
    if not what or draw(st.booleans()):
        cut = draw(st.integers(0, len(data)))
        del data[cut:]
        what.append(f"cut at {cut}")
    return name, bytes(data), ", ".join(what)


_counter = itertools.count()


def _alarm(signum, frame):
    raise Looped(f"no answer after {TIMEOUT_S} s")


def _call(fn, work: Path, name: str, data: bytes, what: str) -> None:
    """``fn(path, out)`` on the damaged bytes: it returns or raises a RigtwinError, in time."""
    case = work / f"case{next(_counter)}"
    case.mkdir()
    path = case / "in.mcap"
    path.write_bytes(data)
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(TIMEOUT_S)
    try:
        fn(path, case / "out")
    except RigtwinError:
        pass
    except Looped:
        pytest.fail(f"{fn.__name__} hangs on {name} ({what})")
    except Exception as exc:  # noqa: BLE001 - what the property is about
        raise AssertionError(f"{fn.__name__} on {name} ({what}): {type(exc).__name__}: {exc}") from exc
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
        shutil.rmtree(case, ignore_errors=True)


def _read(path: Path, out: Path) -> None:
    read_log(path)
    read_log(path, skip_bad_chunks=True, fast=False)


def _info(path: Path, out: Path) -> None:
    log_info(path, check=True)


def _export(path: Path, out: Path) -> None:
    export_parquet(path, out)


def _export_log(path: Path, out: Path) -> None:
    export_log(path, out)


def _recover(path: Path, out: Path) -> None:
    recover(path, out / "fixed.mcap")


PROPERTY = settings(max_examples=EXAMPLES, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow,
                                           HealthCheck.data_too_large])


@pytest.mark.parametrize("fn", [_read, _info, _export, _export_log, _recover],
                         ids=["read_log", "log_info", "export_parquet", "export_log", "recover"])
@PROPERTY
@given(st.data())
def test_damaged_logs_raise_only_rigtwin_errors(bases, work, fn, data):
    name, damaged, what = data.draw(damage(bases), label="damage")
    _call(fn, work, name, damaged, what)


@pytest.mark.parametrize("name", CORPUS)
def test_the_intact_inputs_read(name):
    data = read_log(FIXTURES / name)
    info = log_info(FIXTURES / name, check=True)
    assert not info["problems"] and info["messages"] == sum(t.frame.height for t in data.topics.values())
