"""Issue 14, "nothing lost, nothing mixed": the CLI's outputs, partial results and bad values.

* An existing output is refused unless ``--force`` (untouched: same bytes, same mtime); an input
  is never an output, not even with ``--force``; a folder where a file is expected, a parent that
  is a file: refused before any work.
* A damaged log's export or recovery says on stderr what it could not read and exits 3; ``logs
  info --check`` exits 1 on a CRC-damaged chunk (CONTRACTS: a check that fails).
* Every bad value is one line (``rigtwin: error: ...``) naming the file and the key, exit 2, and
  no output file (nor a ``.part``) is left.

Most cases run the real entry point in-process (:func:`pipeline.cli.main`, the console script's
code: option parsing, one-line errors, exit codes) to keep the file fast; two run it as a
subprocess, as tests/test_cli.py does.
"""

from __future__ import annotations

import os
import re
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import polars as pl
import pytest
import scipy.io
from mcap.reader import make_reader

from helpers import write_example
from pipeline.atomic import check_output
from pipeline.cli import main
from pipeline.errors import OutputError, OutputExistsError, RigtwinError
from pipeline.logs.reader import read_log

TOTAL = 330  # write_example(n=300): 300 samples + 30 events


def cli(capsys, *args: str) -> tuple[int, str, str]:
    """Run ``rigtwin ARGS`` in this process; (exit status, stdout, stderr)."""
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        main([str(a) for a in args])
    out, err = capsys.readouterr()
    code = exc.value.code
    return (0 if code is None else int(code)), out, err


def one_error(code: int, err: str, *needles: str) -> str:
    """The single ``rigtwin: error:`` line of a refused command (exit 2), containing ``needles``."""
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and lines[0].startswith("rigtwin: error: "), (code, err)
    assert "Traceback" not in err
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def snapshot(path: Path) -> tuple[bytes, int]:
    return path.read_bytes(), path.stat().st_mtime_ns


def refused_then_forced(capsys, out: Path, *args: str | Path) -> tuple[int, str, str]:
    """``rigtwin ARGS -o OUT`` over an existing OUT: refused and OUT untouched (same bytes, same
    mtime); then with ``--force``: its result."""
    out.write_bytes(b"an earlier output")
    before = snapshot(out)
    code, _, err = cli(capsys, *args, "-o", out)
    one_error(code, err, f"{out.name}: exists (pass --force to replace it)")
    assert snapshot(out) == before
    return cli(capsys, *args, "-o", out, "--force")


@pytest.fixture(scope="module")
def example(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("safety") / "ex.mcap"
    write_example(path, 300, chunk_size=2048)
    return path


@pytest.fixture(scope="module")
def chunks(example) -> list[tuple[int, int, int]]:
    """(offset, length, messages) of every chunk of ``example``, from mcap's own summary."""
    with open(example, "rb") as f:
        summary = make_reader(f).get_summary()
    data = example.read_bytes()
    out = []
    for ci in summary.chunk_indexes:
        n = sum(struct.unpack_from("<I", data, off + 11)[0] // 16 for off in ci.message_index_offsets.values())
        out.append((ci.chunk_start_offset, ci.chunk_length, n))
    return out


@pytest.fixture
def cut(example, tmp_path) -> Path:
    """``example`` cut in half, as a killed writer leaves it."""
    data = example.read_bytes()
    path = tmp_path / "cut.mcap"
    path.write_bytes(data[: len(data) // 2])
    return path


@pytest.fixture
def crc_damaged(example, chunks, tmp_path) -> tuple[Path, int]:
    """``example`` with one byte of chunk 3's body flipped; (path, messages in that chunk)."""
    off, length, n = chunks[3]
    bad = bytearray(example.read_bytes())
    bad[off + length - 3] ^= 0xFF
    path = tmp_path / "crc.mcap"
    path.write_bytes(bytes(bad))
    return path, n


def _csv(tmp_path: Path, text: str, name: str = "in.csv") -> Path:
    src = tmp_path / name
    src.write_text(text)
    return src


# --- 4. no silent overwrite; fail before the work --------------------------------------------------


def test_check_output_rules(tmp_path):
    f = tmp_path / "f.txt"
    f.write_text("x")
    assert check_output(tmp_path / "new.txt") == tmp_path / "new.txt"
    assert check_output(tmp_path / "a" / "b" / "new.txt") == tmp_path / "a" / "b" / "new.txt"  # creatable
    with pytest.raises(OutputExistsError, match=r"f\.txt: exists \(pass --force to replace it\)"):
        check_output(f)
    assert check_output(f, force=True) == f
    with pytest.raises(OutputError, match="is a folder, expected a file path"):
        check_output(tmp_path, force=True)
    with pytest.raises(OutputError, match=r"f\.txt is a file, expected a folder"):
        check_output(f / "sub" / "x.mcap", force=True)
    with pytest.raises(OutputError, match="is a file, expected a folder"):
        check_output(f, force=True, kind="dir")
    assert check_output(tmp_path / "empty", kind="dir") == tmp_path / "empty"
    (tmp_path / "empty").mkdir()
    assert check_output(tmp_path / "empty", kind="dir") == tmp_path / "empty"
    with pytest.raises(OutputExistsError, match="not empty"):
        check_output(tmp_path, kind="dir")
    link = tmp_path / "link.txt"
    link.symlink_to(f)
    for same in (f, link, tmp_path / "." / "f.txt"):
        with pytest.raises(OutputError, match="is the input"):
            check_output(same, force=True, inputs=(f,))
    assert issubclass(OutputError, RigtwinError) and issubclass(OutputExistsError, FileExistsError)


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write in any folder")
def test_check_output_refuses_a_folder_it_cannot_write(tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o500)
    try:
        with pytest.raises(OutputError, match="no permission to write in"):
            check_output(locked / "sub" / "x.mcap")
    finally:
        locked.chmod(0o700)


def test_log_refuses_an_existing_output_before_recording(capsys, tmp_path):
    out = tmp_path / "run.mcap"
    out.write_bytes(b"an earlier recording")
    before = snapshot(out)
    # the port does not exist: had the check not come first, the error would be about the port
    code, _, err = cli(capsys, "log", "--port", tmp_path / "no-port", "--experiment", "interactions", "-o", out)
    one_error(code, err, "run.mcap: exists (pass --force to replace it)")
    assert snapshot(out) == before
    code, _, err = cli(capsys, "log", "--port", tmp_path / "no-port", "--experiment", "interactions",
                       "-o", tmp_path)
    one_error(code, err, "is a folder, expected a file path")


@pytest.mark.parametrize("option, value, needle", [
    ("--duration", "inf", "--duration: expected a finite number of seconds > 0, got inf"),
    ("--duration", "nan", "--duration: expected a finite number of seconds > 0, got nan"),
    ("--duration", "0", "--duration: expected a finite number of seconds > 0, got 0.0"),
    ("--duration", "-5", "--duration: expected a finite number of seconds > 0, got -5.0"),
    ("--baud", "0", "--baud: expected a baud rate > 0, got 0"),
    ("--baud", "-9600", "--baud: expected a baud rate > 0, got -9600"),
])
def test_log_refuses_bad_duration_and_baud(capsys, tmp_path, option, value, needle):
    code, _, err = cli(capsys, "log", "--port", tmp_path / "no-port", "--experiment", "interactions",
                       option, value, "-o", tmp_path / "run.mcap")
    one_error(code, err, needle)
    assert list(tmp_path.iterdir()) == []


def test_import_refuses_an_existing_output_unless_force(capsys, tmp_path):
    src = _csv(tmp_path, "t,y\n0,1\n0.5,2\n1,3\n")
    out = tmp_path / "a.mcap"
    code, _, err = refused_then_forced(capsys, out, "logs", "import", src, "--format", "csv")
    assert code == 0, err
    assert read_log(out).frame("/import/data")["y"].to_list() == [1.0, 2.0, 3.0]
    code, _, err = cli(capsys, "logs", "import", src, "--format", "csv", "-o", src, "--force")
    one_error(code, err, "is the input")
    assert src.read_text() == "t,y\n0,1\n0.5,2\n1,3\n"


def test_export_single_parquet_refused_unless_force(capsys, example, tmp_path):
    one = tmp_path / "psi.parquet"
    code, _, err = refused_then_forced(capsys, one, "logs", "export", example, "--topic", "/rig/sample")
    assert code == 0, err
    assert pl.read_parquet(one).height == 300


def test_export_folder_refused_when_not_empty_unless_force(capsys, example, tmp_path):
    folder = tmp_path / "out"
    folder.mkdir()
    old = folder / "rig.sample.parquet"
    old.write_bytes(b"an earlier export")
    keep = folder / "notes.txt"
    keep.write_text("mine")
    before = snapshot(old)
    code, _, err = cli(capsys, "logs", "export", example, "-o", folder)
    one_error(code, err, "is a folder that is not empty (pass --force to write into it)")
    assert snapshot(old) == before and sorted(p.name for p in folder.iterdir()) == ["notes.txt", "rig.sample.parquet"]
    code, _, err = cli(capsys, "logs", "export", example, "-o", folder, "--force")
    assert code == 0, err
    assert pl.read_parquet(old).height == 300 and keep.read_text() == "mine"
    code, _, err = cli(capsys, "logs", "export", example, "-o", keep, "--force")  # a file where a folder is wanted
    one_error(code, err, "notes.txt: is a file, expected a folder")
    code, _, err = cli(capsys, "logs", "export", example, "-o", keep / "sub")  # its parent is a file
    one_error(code, err, "notes.txt is a file, expected a folder")


def test_recover_refuses_existing_output_and_never_its_input(capsys, cut, tmp_path):
    out = tmp_path / "fixed.mcap"
    code, stdout, _ = refused_then_forced(capsys, out, "logs", "recover", cut)
    assert code == 3 and stdout.startswith("recovered ")
    assert read_log(out).indexed
    original = snapshot(cut)
    link = tmp_path / "alias.mcap"
    link.symlink_to(cut)
    for target in (cut, link, tmp_path / "." / cut.name):
        code, _, err = cli(capsys, "logs", "recover", cut, "-o", target, "--force")
        one_error(code, err, "is the input", "never replaced, even with --force")
        assert snapshot(cut) == original


def test_recover_of_a_part_file_onto_its_final_name_keeps_the_part(capsys, cut, tmp_path):
    """``recover X.mcap.part -o X.mcap``: the temporary output must not be the input's name."""
    part = tmp_path / "run.mcap.part"
    part.write_bytes(cut.read_bytes())
    original = part.read_bytes()
    code, stdout, err = cli(capsys, "logs", "recover", part, "-o", tmp_path / "run.mcap")
    assert code == 3, err
    assert part.read_bytes() == original
    assert read_log(tmp_path / "run.mcap").indexed
    assert int(stdout.split()[1]) == sum(td.frame.height for td in read_log(tmp_path / "run.mcap").topics.values()) > 0


def test_report_refuses_existing_page_and_a_folder(capsys, tmp_path):
    root = tmp_path / "root"
    root.mkdir()
    page = tmp_path / "page.html"
    code, stdout, err = refused_then_forced(capsys, page, "report", "--root", root)
    assert code == 0 and stdout.startswith("wrote "), err
    assert "rigtwin validation report" in page.read_text()
    folder = tmp_path / "pages"
    folder.mkdir()
    code, _, err = cli(capsys, "report", "--root", root, "-o", folder, "--force")
    one_error(code, err, "pages: is a folder, expected a file path")
    assert list(folder.iterdir()) == []


# --- 5. partial results are never silent ------------------------------------------------------------


def test_export_of_a_truncated_log_says_what_it_lost_and_exits_3(capsys, cut, tmp_path):
    code, stdout, err = cli(capsys, "logs", "export", cut, "-o", tmp_path / "out")
    assert code == 3, err
    rows = sum(pl.read_parquet(p).height for p in (tmp_path / "out").glob("*.parquet"))
    assert 0 < rows < TOTAL and "/rig/sample -> " in stdout
    last = err.strip().splitlines()[-1]
    m = re.fullmatch(rf"rigtwin: warning: {re.escape(str(cut))}: exported {rows} messages; an unknown number could "
                     r"not be read: the file is cut at byte (\d+), its last (\d+) bytes unreadable", last)
    assert m and int(m[2]) == cut.stat().st_size - int(m[1]) > 0, last


def test_export_of_a_crc_damaged_log_counts_the_skipped_chunk(capsys, crc_damaged, tmp_path):
    path, in_chunk = crc_damaged
    code, _, err = cli(capsys, "logs", "export", path, "-o", tmp_path / "out")
    assert code == 3, err
    rows = sum(pl.read_parquet(p).height for p in (tmp_path / "out").glob("*.parquet"))
    assert rows == TOTAL - in_chunk and in_chunk > 0
    assert f"exported {rows} messages; {in_chunk} could not be read" in err
    code, _, err = cli(capsys, "logs", "export", path, "--topic", "/rig/event", "-o", tmp_path / "ev.parquet")
    events = pl.read_parquet(tmp_path / "ev.parquet").height
    if events == 30:  # the damaged chunk held no event
        assert code == 0, err
    else:
        assert code == 3 and f"exported {events} messages; {30 - events} could not be read" in err


def test_export_of_an_intact_log_exits_0_without_a_word(capsys, example, tmp_path):
    code, _, err = cli(capsys, "logs", "export", example, "-o", tmp_path / "out")
    assert (code, err) == (0, "")


def test_info_check_exits_1_on_a_crc_damaged_chunk(capsys, crc_damaged, example, chunks):
    path, _ = crc_damaged
    code, _, _ = cli(capsys, "logs", "info", path)
    assert code == 0  # without --check the summary is trusted: nothing is decompressed
    code, stdout, _ = cli(capsys, "logs", "info", path, "--check")
    assert code == 1 and f"chunk at byte offset {chunks[3][0]} skipped" in stdout
    code, stdout, _ = cli(capsys, "logs", "info", path, "--check", "--json")
    assert code == 1 and '"problems": ["chunk at byte offset' in stdout
    code, _, _ = cli(capsys, "logs", "info", example, "--check")
    assert code == 0


def test_recover_message_agrees_with_its_exit_code(capsys, example, cut, tmp_path):
    code, stdout, _ = cli(capsys, "logs", "recover", cut, "-o", tmp_path / "a.mcap")
    assert code == 3 and "(0 lost)" not in stdout
    assert "an unknown number lost: the file is cut at byte" in stdout
    plain = tmp_path / "plain.mcap"
    write_example(plain, 300, chunk_size=2048, compression="none")
    data = plain.read_bytes()
    with open(plain, "rb") as f:
        ci = make_reader(f).get_summary().chunk_indexes[4]
    (tmp_path / "mid.mcap").write_bytes(data[: ci.chunk_start_offset + ci.chunk_length * 3 // 4])
    code, stdout, _ = cli(capsys, "logs", "recover", tmp_path / "mid.mcap", "-o", tmp_path / "b.mcap")
    recovered, lost = int(stdout.split()[1]), int(stdout.split("(at least ")[1].split()[0])
    assert code == 3 and lost > 0 and recovered + lost <= TOTAL  # the cut chunk's complete records count
    head = tmp_path / "head.mcap"
    head.write_bytes(data[:40])
    code, stdout, _ = cli(capsys, "logs", "recover", head, "-o", tmp_path / "c.mcap")
    assert (code, stdout.strip()) == (1, "recovered 0 messages (an unknown number lost: the file is cut at byte 8, "
                                         "its last 32 bytes unreadable)")


def test_recover_missing_or_unreadable_input_is_an_error(capsys, tmp_path):
    code, _, err = cli(capsys, "logs", "recover", tmp_path / "missing.mcap", "-o", tmp_path / "x.mcap")
    one_error(code, err, "missing.mcap: no such file")
    code, _, err = cli(capsys, "logs", "recover", tmp_path, "-o", tmp_path / "x.mcap")
    one_error(code, err, "is a directory, expected an MCAP file")
    (tmp_path / "zip.mcap").write_bytes(b"PK\x03\x04 zip")
    code, _, err = cli(capsys, "logs", "recover", tmp_path / "zip.mcap", "-o", tmp_path / "x.mcap")
    assert code == 1 and "not an MCAP file" in err and "nothing recovered" in err
    assert not (tmp_path / "x.mcap").exists()


# --- 6. every bad value: one line naming the key, nothing written ----------------------------------


def test_model_info_with_a_corrupt_metrics_file(capsys, tmp_path):
    from pipeline.models import NARXModel, save_model

    save_model(NARXModel(), tmp_path / "m", metrics={"val_loss": 0.1})
    code, stdout, _ = cli(capsys, "model", "info", tmp_path / "m", "--json")
    assert code == 0 and '"val_loss": 0.1' in stdout
    (tmp_path / "m" / "metrics.json").write_text('{"val_loss": 0.1,')
    code, _, err = cli(capsys, "model", "info", tmp_path / "m")
    one_error(code, err, "metrics.json: expected JSON, got invalid JSON at line 1 column")
    (tmp_path / "m" / "metrics.json").write_text("[1, 2]")
    code, _, err = cli(capsys, "model", "info", tmp_path / "m")
    one_error(code, err, "metrics.json: expected a JSON object, got list")


@pytest.mark.parametrize("text, needles", [
    ("t,y\n0,1\n1,\n2,3\n", ["column 'y': row 1 is empty, expected a number", "--missing drop or keep-nan"]),
    ("t,y\n0,1\n1,nan\n2,3\n", ["column 'y': row 1 is NaN, expected a number"]),
    ("t,y\n0,1\n,2\n2,3\n", ["time column 't': row 1 is empty, expected a finite number"]),
    ("t,y,y\n0,1,2\n", ["columns 2 and 3 are both named 'y': expected distinct column names"]),
    ("t,Psi [deg],psi deg\n0,1,2\n", ["columns 'Psi [deg]' and 'psi deg' both become field 'psi_deg'"]),
    ("t,y\n", ["the table has no rows: expected at least one data row after the header ['t', 'y']"]),
    ("", ["empty file: expected a CSV header row and at least one data row"]),
    ("t,y\n0,1\n1e10,2\n", ["time column 't': row 1 is 10000000000.0 s, which overflows int64 nanoseconds: "
                            "expected times below 9.22337e+09 s"]),
    ("t,y\n0,1\n1,abc\n", ["column 'y': expected numbers, got 'abc' in row 1"]),
    ("t,y\n0,1\n1,2\n", None),  # the control: the same command succeeds
])
def test_import_bad_values_are_one_line_and_write_nothing(capsys, tmp_path, text, needles):
    src = _csv(tmp_path, text)
    out = tmp_path / "o" / "x.mcap"
    code, _, err = cli(capsys, "logs", "import", src, "--format", "csv", "-o", out)
    if needles is None:
        assert code == 0 and out.exists(), err
        return
    one_error(code, err, "in.csv: ", *needles)
    assert not out.exists() and not out.with_name("x.mcap.part").exists()


def test_import_missing_cells_by_option(capsys, tmp_path):
    src = _csv(tmp_path, "t,y,z\n0,1,10\n1,,11\n2,3,nan\n3,4,13\n")
    code, stdout, err = cli(capsys, "logs", "import", src, "--format", "csv", "-o", tmp_path / "d.mcap",
                            "--missing", "drop")
    assert code == 0 and "dropped 2 rows with an empty or NaN cell" in stdout, err
    frame = read_log(tmp_path / "d.mcap").frame("/import/data")
    assert frame["y"].to_list() == [1.0, 4.0] and frame["log_time_ns"].to_list() == [0, 3_000_000_000]
    code, _, err = cli(capsys, "logs", "import", src, "--format", "csv", "-o", tmp_path / "k.mcap",
                       "--missing", "keep-nan")
    assert code == 0, err
    frame = read_log(tmp_path / "k.mcap").frame("/import/data")
    assert np.isnan(frame["y"].to_numpy()[1]) and np.isnan(frame["z"].to_numpy()[2]) and frame.height == 4
    code, _, err = cli(capsys, "logs", "import", src, "--format", "csv", "-o", tmp_path / "b.mcap",
                       "--missing", "zero")
    one_error(code, err, "--missing: expected one of error, drop, keep-nan, got 'zero'")
    only_missing = _csv(tmp_path, "t,y\n0,\n1,nan\n", "gone.csv")
    code, _, err = cli(capsys, "logs", "import", only_missing, "--format", "csv", "-o", tmp_path / "g.mcap",
                       "--missing", "drop")
    one_error(code, err, "gone.csv: the table has no rows left after dropping 2 rows with missing cells")
    assert not (tmp_path / "b.mcap").exists() and not (tmp_path / "g.mcap").exists()


def test_import_bad_mat_files(capsys, tmp_path):
    fake = tmp_path / "fake.mat"
    fake.write_text("t,y\n0,1\n")
    code, _, err = cli(capsys, "logs", "import", fake, "--format", "mat", "-o", tmp_path / "x.mcap")
    one_error(code, err, "fake.mat: not a MATLAB MAT file: expected a MAT v5/v7 header", "got b't,y\\n0,1\\n'")
    t = np.arange(4.0)
    scipy.io.savemat(tmp_path / "dup.mat", {"t": t, "u": np.vstack([t, t]).T, "u_0": t})
    code, _, err = cli(capsys, "logs", "import", tmp_path / "dup.mat", "--format", "mat", "-o", tmp_path / "x.mcap")
    one_error(code, err, "column 0 of variable 'u' and variable 'u_0' both become column 'u_0'")
    scipy.io.savemat(tmp_path / "nan.mat", {"t": t, "y": np.array([0.0, np.nan, 2.0, 3.0])})
    code, _, err = cli(capsys, "logs", "import", tmp_path / "nan.mat", "--format", "mat", "-o", tmp_path / "x.mcap")
    one_error(code, err, "nan.mat: column 'y': row 1 is NaN, expected a number")
    assert not (tmp_path / "x.mcap").exists()


def test_refusals_as_a_real_process(example, tmp_path):
    """The console script's path end to end: the output check and a partial export."""
    def rigtwin(*args):
        return subprocess.run([sys.executable, "-m", "pipeline.cli", *map(str, args)], capture_output=True,
                              text=True, timeout=120)

    src = _csv(tmp_path, "t,y\n0,1\n1,nan\n")
    r = rigtwin("logs", "import", src, "--format", "csv", "-o", example)
    assert r.returncode == 2 and r.stderr.strip().splitlines() == [f"rigtwin: error: {example}: exists (pass --force to replace it)"]
    data = example.read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[: len(data) // 2])
    r = rigtwin("logs", "export", tmp_path / "cut.mcap", "-o", tmp_path / "out")
    assert r.returncode == 3 and "could not be read" in r.stderr.strip().splitlines()[-1]
