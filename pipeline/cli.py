"""The ``rigtwin`` command line (Typer + rich).

Errors that rigtwin raises on purpose (:class:`~pipeline.errors.RigtwinError`) are printed as one
line on stderr, ``rigtwin: error: <file>: <what is wrong>``, with exit status 2; ``--debug``
shows the traceback instead. Usage errors exit 2 as well (click's convention). Exit status 3 is a
partial result that the command says on stderr (``logs export`` / ``logs recover`` of a damaged
file, ``logs import`` of a truncated or corrupt ULog); exit status 1 is a check that failed
(``logs info --check`` finding damage) or, for ``logs recover``, nothing recoverable.

Outputs (``-o``) are checked before any work (:func:`pipeline.atomic.check_output`): an existing
one is refused unless ``--force``; an input is never an output, not even with ``--force``.

Commands (docs/reference.md): ``logs info``, ``logs export``, ``logs recover``, ``logs import``,
``sim-rig`` (the virtual rig), ``log`` (record an experiment), ``control`` (a designed controller
on the rig, host in the loop), ``deploy`` (a bundle's controller onto the rig), ``model info``,
``report``, ``benchmarks list`` / ``benchmarks fetch`` (the system-identification benchmarks' files).
"""

from __future__ import annotations

import json
import logging
import sys
from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.console import Console
from rich.table import Table

from pipeline import __version__
from pipeline.atomic import check_output
from pipeline.errors import OptionError, RigtwinError

__all__ = ["app", "main"]

app = typer.Typer(
    name="rigtwin",
    help="From rig and flight logs (MCAP) to a validated neural digital twin and deployed controllers.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)
logs_app = typer.Typer(help="Inspect, export and recover MCAP log files.", no_args_is_help=True)
app.add_typer(logs_app, name="logs")
model_app = typer.Typer(help="Inspect trained model folders.", no_args_is_help=True)
app.add_typer(model_app, name="model")
bench_app = typer.Typer(help="The public system-identification benchmarks' data (docs/benchmarks.md).",
                        no_args_is_help=True)
app.add_typer(bench_app, name="benchmarks")


_out = Console(soft_wrap=True)
_err = Console(stderr=True, soft_wrap=True)

#: exit status of a partial result (said on stderr): some messages could not be read
PARTIAL = 3
Force = Annotated[bool, typer.Option("--force", help="Replace an existing output (never an input).")]


def _warn(line: str) -> None:
    _err.print(line, highlight=False, markup=False)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"rigtwin {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True,
                                          help="Print the version and exit.")] = False,
    debug: Annotated[bool, typer.Option("--debug", help="Show tracebacks and debug logging.")] = False,
) -> None:
    """rigtwin command line."""
    logging.basicConfig(level=logging.DEBUG if debug else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")


def _fmt_ns(ns: int | None) -> str:
    if ns is None:
        return "-"
    return f"{ns / 1e9:.9f} s"


@logs_app.command("info")
def logs_info(
    file: Annotated[Path, typer.Argument(help="MCAP file.")],
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object (docs/reference.md keys).")] = False,
    check: Annotated[bool, typer.Option("--check", help="Decompress and CRC-check every chunk.")] = False,
) -> None:
    """Summarise an MCAP file: channels, counts, time range, metadata, problems.

    Exit status: 0; with --check, 1 when the check finds a damaged chunk or any other problem.
    """
    from pipeline.logs.info import log_info

    info = log_info(file, check=check)
    damaged = 1 if check and info["problems"] else 0
    if as_json:
        typer.echo(json.dumps(info))
        raise typer.Exit(damaged)
    duration = (info["end_ns"] - info["start_ns"]) / 1e9 if info["messages"] else 0.0
    _out.print(f"[bold]{info['path']}[/]  profile={info['profile']!r}  library={info['library']!r}")
    _out.print(
        f"messages: {info['messages']}   chunks: {info['chunks']}   indexed: {info['indexed']}   "
        f"start: {_fmt_ns(info['start_ns'])}   duration: {duration:.3f} s"
    )
    table = Table("topic", "messages", "schema", "schema enc.", "message enc.")
    for ch in info["channels"]:
        table.add_row(ch["topic"], str(ch["messages"]), ch["schema_name"] or "-",
                      ch["schema_encoding"] or "-", ch["message_encoding"])
    _out.print(table)
    if info["metadata"]:
        _out.print("metadata: " + ", ".join(info["metadata"]))
    if info["attachments"]:
        _out.print("attachments: " + ", ".join(info["attachments"]))
    for p in info["problems"]:
        _out.print(f"[yellow]problem:[/] {p}", highlight=False)
    raise typer.Exit(damaged)


@logs_app.command("export")
def logs_export(
    file: Annotated[Path, typer.Argument(help="MCAP file.")],
    out: Annotated[Path, typer.Option("-o", "--output", help="Output folder, or OUT.parquet for one topic.")],
    topic: Annotated[Optional[list[str]], typer.Option("--topic", "-t", help="Topic to export (repeatable; default all).")] = None,
    force: Force = False,
) -> None:
    """Export topics to parquet (one file per topic, flattened fields, log_time_ns).

    Exit status: 0; 3 when the file is damaged: the readable messages are written and stderr
    says how many could not be read.
    """
    from pipeline.logs.export import export_log

    check_output(out, force=force, kind="file" if out.suffix == ".parquet" else "dir", inputs=(file,))
    result = export_log(file, out, topic or None)
    for t, path in result.written.items():
        _out.print(f"{t} -> {path}", highlight=False)
    if result.loss.lossy:
        for p in result.problems:
            _warn(f"problem: {p}")
        _warn(f"rigtwin: warning: {result.summary(file)}")
        raise typer.Exit(PARTIAL)


@logs_app.command("recover")
def logs_recover(
    broken: Annotated[Path, typer.Argument(help="Damaged MCAP file (e.g. a killed logger's .part).")],
    out: Annotated[Path, typer.Option("-o", "--output", help="Where to write the recovered, indexed file.")],
    compression: Annotated[str, typer.Option(help="Chunk compression of the output: zstd, lz4 or none.")] = "zstd",
    force: Force = False,
) -> None:
    """Salvage every complete message into a new, fully indexed file (never over BROKEN).

    Exit status: 0 nothing lost, 3 some messages lost (or maybe lost: the summary says which),
    1 nothing recoverable (not an MCAP file, or no complete message); 2 an error (a missing or
    unreadable BROKEN, a refused output).
    """
    from pipeline.errors import NotMcapError
    from pipeline.logs.recovery import recover

    if compression not in ("zstd", "lz4", "none"):
        raise typer.BadParameter(f"expected zstd, lz4 or none, got {compression!r}", param_hint="--compression")
    check_output(out, force=force, inputs=(broken,))
    try:
        result = recover(broken, out, compression=compression)
    except NotMcapError as exc:
        _warn(f"rigtwin: error: {exc}; nothing recovered")
        raise typer.Exit(1) from None
    for p in result.problems:
        _warn(f"problem: {p}")
    typer.echo(result.summary())
    raise typer.Exit(result.exit_code)


@logs_app.command("import")
def logs_import(
    file: Annotated[Path, typer.Argument(help="A CSV (header row), MATLAB .mat or PX4 ULog (.ulg) file.")],
    out: Annotated[Path, typer.Option("-o", "--output", help="The MCAP file to write.")],
    fmt: Annotated[str, typer.Option("--format", "-f", help="csv, mat or ulog.")],
    time: Annotated[str, typer.Option("--time", help="Name of the time column / variable (csv, mat).")] = "t",
    time_unit: Annotated[str, typer.Option(help="Unit of the time column: s, ms, us or ns (csv, mat).")] = "s",
    topic: Annotated[Optional[list[str]], typer.Option(
        "--topic", help="csv, mat: the topic of the imported stream (one; default /import/data). "
                        "ulog: a uORB topic to import (repeatable; default all).")] = None,
    column: Annotated[Optional[list[str]], typer.Option("--column", "-c", help="Columns to import (repeatable; default all; csv, mat).")] = None,
    unit: Annotated[Optional[list[str]], typer.Option("--unit", help="COLUMN=UNIT (repeatable; csv, mat).")] = None,
    missing: Annotated[str, typer.Option("--missing", help="Empty or NaN cells: error (default), drop (their rows) or keep-nan (csv, mat).")] = "error",
    force: Force = False,
) -> None:
    """Convert a time-series table or a PX4 flight log to MCAP with rigtwin's conventions.

    csv, mat: one fixed-layout topic. ulog: one fixed-layout topic per uORB topic instance
    (/px4/<name>[_<multi_id>], docs/formats.md). Exit status: 0; 3 when the ULog is truncated or
    corrupt: its readable part is written and stderr says what was lost.
    """
    if fmt not in ("csv", "mat", "ulog"):
        raise typer.BadParameter(f"expected csv, mat or ulog, got {fmt!r}", param_hint="--format")
    if fmt == "ulog":
        given = [name for name, used in (("--time", time != "t"), ("--time-unit", time_unit != "s"),
                                         ("--column", bool(column)), ("--unit", bool(unit)),
                                         ("--missing", missing != "error")) if used]
        if given:
            raise OptionError(f"{', '.join(given)}: apply to --format csv and mat only, not ulog "
                              "(--topic selects uORB topics)")
        _import_ulog(file, out, topic or None, force)     # import_ulog checks OUT before any work
        return
    from pipeline.logs.importer import MISSING, import_table

    if missing not in MISSING:
        raise OptionError(f"--missing: expected one of {', '.join(MISSING)}, got {missing!r}")
    if topic is not None and len(topic) > 1:
        raise OptionError(f"--topic: --format {fmt} writes one topic, expected at most one --topic, got {len(topic)}: "
                          f"{', '.join(topic)}")
    check_output(out, force=force, inputs=(file,))
    units = {}
    for item in unit or []:
        if "=" not in item:
            raise typer.BadParameter(f"expected COLUMN=UNIT, got {item!r}", param_hint="--unit")
        k, v = item.split("=", 1)
        units[k] = v
    res = import_table(file, out, fmt, time_column=time, time_unit=time_unit,
                       topic=topic[0] if topic else "/import/data", columns=column or None, units=units,
                       missing=missing)
    _out.print(f"imported {res.rows} rows x {len(res.fields)} columns into {res.path} ({res.topic})", highlight=False)
    if res.dropped:
        _out.print(f"dropped {res.dropped} rows with an empty or NaN cell (--missing drop)", highlight=False)
    if res.skipped:
        _out.print(f"skipped (not numeric or not of the time vector's length): {', '.join(res.skipped)}", highlight=False)


def _import_ulog(file: Path, out: Path, topics: list[str] | None, force: bool) -> None:
    """``logs import --format ulog``: the summary on stdout, what was lost or skipped on stderr."""
    from pipeline.logs.ulog import import_ulog

    res = import_ulog(file, out, topics=topics, force=force)
    _out.print(res.summary(), highlight=False, markup=False)
    for p in res.problems:
        _warn(f"problem: {p}")
    if res.partial:
        _warn(f"rigtwin: warning: {file}: damaged ULog: imported its readable part, {res.messages} messages")
        raise typer.Exit(PARTIAL)


@model_app.command("info")
def model_info_cmd(
    folder: Annotated[Path, typer.Argument(help="A model folder (config.json + weights).")],
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object (docs/reference.md keys).")] = False,
) -> None:
    """Family, trainable parameters, states, inputs, outputs and Ts of a saved model."""
    from pipeline.models.io import model_info

    info = model_info(folder)
    if as_json:
        typer.echo(json.dumps(info))
        return
    for key in ("family", "parameters", "states", "inputs", "outputs", "ts", "input_delay"):
        value = info.get(key)
        _out.print(f"{key:>11}: {', '.join(value) if isinstance(value, (list, tuple)) else value}", highlight=False)


@bench_app.command("list")
def benchmarks_list_cmd(
    data: Annotated[Optional[Path], typer.Option("--data", help="The data folder (default $RIGTWIN_DATA/sysid).")] = None,
) -> None:
    """Each benchmark's files: found where (loader or flat layout), and whether their SHA-256 is the expected one.

    Exit status 1 when a file is missing or differs."""
    from pipeline.sysid.catalog import BENCHMARKS
    from pipeline.sysid.source import BenchmarkDataError, default_root, find_file, read_verified

    root = default_root() if data is None else data
    bad = 0
    for b in BENCHMARKS.values():
        for f in b.files:
            path = find_file(root, f)
            if path is None:
                state, bad = "missing", bad + 1
            else:
                try:
                    read_verified(path, f)
                    state = f"ok  {path}"
                except BenchmarkDataError as exc:
                    state, bad = f"differs: {exc}", bad + 1
            _out.print(f"{b.name:>15}  {f.mirror_path:<34} {state}", highlight=False, markup=False)
    if bad:
        _warn(f"rigtwin: {bad} file(s) missing or different under {root}: `rigtwin benchmarks fetch --from FOLDER` "
              "copies and checks them (docs/benchmarks.md)")
        raise typer.Exit(1)


@bench_app.command("fetch")
def benchmarks_fetch_cmd(
    names: Annotated[Optional[list[str]], typer.Argument(help="Benchmarks (default all: silverbox, cascaded_tanks, emps).")] = None,
    source: Annotated[Optional[Path], typer.Option("--from", help="A local folder holding the files (either layout); "
                                                   "without it the official loader downloads them.")] = None,
    to: Annotated[Optional[Path], typer.Option("--to", help="The data folder to fill (default $RIGTWIN_DATA/sysid).")] = None,
    force: Force = False,
) -> None:
    """Copy (or download) the benchmarks' files into the data folder, each verified against its SHA-256."""
    from pipeline.sysid.source import default_root, fetch

    dest = default_root() if to is None else to
    result = fetch(names, dest, source, force=force)
    for p in result.copied:
        _out.print(f"copied   {p}", highlight=False, markup=False)
    for p in result.present:
        _out.print(f"present  {p}", highlight=False, markup=False)
    _out.print(f"{len(result.copied)} copied, {len(result.present)} already present, all verified -> {dest}",
               highlight=False, markup=False)


@app.command("sim-rig")
def sim_rig(
    truth: Annotated[Optional[Path], typer.Option("--truth", help="Truth parameters (YAML, as --dump-truth prints).")] = None,
    dump_truth: Annotated[bool, typer.Option("--dump-truth", help="Print the default truth parameters as YAML and exit.")] = False,
    seed: Annotated[int, typer.Option(help="Seed of the plant's noise and of --corrupt-rate.")] = 0,
    speed: Annotated[float, typer.Option(help="K times faster than real time; 0 = as fast as the host keeps up.")] = 1.0,
    corrupt_rate: Annotated[float, typer.Option(help="Probability of flipping a bit in each outgoing byte.")] = 0.0,
    drop_after: Annotated[Optional[float], typer.Option(help="Simulate a cable pull this many seconds after the experiment starts.")] = None,
    drop_pause: Annotated[float, typer.Option(help="How long the cable stays pulled (s).")] = 2.0,
    drop_after_chunks: Annotated[Optional[int], typer.Option(help="Simulate a cable pull after acknowledging this many chunks of a parameter upload.")] = None,
    link: Annotated[Optional[Path], typer.Option(help="Where to put the port's stable path (a symlink to the pty).")] = None,
) -> None:
    """Run the virtual CE 150 rig behind a pseudo-terminal; the first stdout line is its port."""
    from pipeline.plants.base import dump_params
    from pipeline.plants.ce150 import CE150TruthParams
    from pipeline.rig.virtual import SimOptions, VirtualRig

    if dump_truth:
        typer.echo(dump_params(CE150TruthParams()), nl=False)
        return
    if speed < 0:
        raise typer.BadParameter(f"expected >= 0, got {speed}", param_hint="--speed")
    if not 0.0 <= corrupt_rate < 1.0:
        raise typer.BadParameter(f"expected a probability in [0, 1), got {corrupt_rate}", param_hint="--corrupt-rate")
    from pipeline.control.image import CImage  # the deployed controller runs through the device's C loader

    rig = VirtualRig(SimOptions(truth_path=truth, seed=seed, speed=speed, corrupt_rate=corrupt_rate,
                                drop_after_s=drop_after, drop_pause_s=drop_pause, link_path=link, image_loader=CImage,
                                drop_after_chunks=drop_after_chunks))
    raise typer.Exit(rig.run())


class _Status:
    """The live status line of ``rigtwin log`` (rich on a terminal, a line every 5 s otherwise)."""

    def __init__(self) -> None:
        self.start = None
        self.last_print = 0.0
        self.live = None
        self.recording = False

    def __call__(self, st: dict) -> None:
        import math
        import time

        now = time.monotonic()
        if "waiting" in st:  # the logger waits for a vanished rig to come back
            line = f"waiting for the rig on {st['port']} (attempt {st['waiting']})"
            if _err.is_terminal and self.live is not None:
                self.live.update(line)
            else:
                _err.print(line, highlight=False, markup=False)
            return
        if self.start is None:
            self.start = (now, st["samples"])
        elapsed = now - self.start[0]
        rate = (st["samples"] - self.start[1]) / elapsed if elapsed > 0 else 0.0
        total_s = st["n"] * st["ts"]
        done_s = st["k"] * st["ts"]
        line = (f"segment {st['segment'] + 1}/{st['segments']}  {done_s:7.1f}/{total_s:.0f} s rig time  "
                f"{st['samples']} samples  {rate:7.0f} samples/s  lost {st['frames_lost']}  crc {st['crc_errors']}  gaps {st['gaps']}  "
                f"psi {math.degrees(st['psi']):6.1f} (ref {math.degrees(st['psi_ref']):6.1f}) deg  "
                f"phi {math.degrees(st['phi']):7.1f} (ref {math.degrees(st['phi_ref']):7.1f}) deg")
        if _err.is_terminal:
            if self.live is None:
                from rich.live import Live

                self.live = Live(console=_err, refresh_per_second=4, transient=True)
                self.live.start()
            self.live.update(line)
        elif now - self.last_print >= 5.0 or (st["samples"] and not self.recording):
            # a line every 5 s, and one as soon as the first samples are recorded
            self.last_print, self.recording = now, self.recording or bool(st["samples"])
            _err.print(line, highlight=False, markup=False)

    def close(self) -> None:
        if self.live is not None:
            self.live.stop()


@app.command("log")
def log_cmd(
    port: Annotated[str, typer.Option("--port", "-p", help="Serial port of the rig (or the path sim-rig printed).")],
    experiment: Annotated[str, typer.Option("--experiment", "-e", help="interactions, elevation, azimuth, or a design YAML file.")],
    out: Annotated[Path, typer.Option("-o", "--output", help="The MCAP file to write.")],
    duration: Annotated[Optional[float], typer.Option(help="Seconds of rig time per segment (default: the design's).")] = None,
    baud: Annotated[int, typer.Option(help="Baud rate.")] = 921_600,
    params: Annotated[Optional[Path], typer.Option(help="params.yaml whose `logs` section sets the writer.")] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No status line.")] = False,
    force: Force = False,
) -> None:
    """Run an experiment on the rig and record it to MCAP (Ctrl-C stops cleanly)."""
    import math

    from pipeline.config import load_section
    from pipeline.logs.params import LogsParams
    from pipeline.experiments.designs import load_design
    from pipeline.rig.logger import record

    if duration is not None and not (math.isfinite(duration) and duration > 0):
        raise OptionError(f"--duration: expected a finite number of seconds > 0, got {duration}")
    if baud <= 0:
        raise OptionError(f"--baud: expected a baud rate > 0, got {baud}")
    check_output(out, force=force)
    design, text = load_design(experiment)
    logs = load_section(params, LogsParams) if params else LogsParams()
    status = None if quiet else _Status()
    try:
        stats = record(port, design, text, out, baud=baud, duration_s=duration, logs=logs, status=status,
                       force=force)
    finally:
        if status is not None:
            status.close()
    how = "stopped by the user" if stats.stopped_by_user else "complete"
    _err.print(
        f"recorded {stats.samples} samples to {out} ({how}; {stats.frames_lost} frames lost, "
        f"{stats.crc_errors} CRC errors, {stats.frame_errors} frame errors, {stats.gap_samples} samples in "
        f"{stats.gaps} gaps, {stats.reconnects} reconnects)", highlight=False, markup=False)


@app.command("control")
def control_cmd(
    port: Annotated[str, typer.Option("--port", "-p", help="Serial port of the rig (or the path sim-rig printed).")],
    design: Annotated[Path, typer.Option("--design", "-d", help="A design of the design stage (models/controllers/[graybox/]NAME.json).")],
    model: Annotated[Path, typer.Option("--model", "-m", help="The folder of the model it was designed from: models/<family> (black box) or models/graybox.")],
    out: Annotated[Path, typer.Option("-o", "--output", help="The MCAP file to record the run to.")],
    params: Annotated[Optional[Path], typer.Option(help="params.yaml whose design.evaluate section sets the reference (default: its defaults).")] = None,
    duration: Annotated[Optional[float], typer.Option(help="Seconds of scored reference (default: design.evaluate's standard size).")] = None,
    settle: Annotated[Optional[float], typer.Option(help="Seconds on the reference's first value before it (default: design.evaluate.settle_s).")] = None,
    seed: Annotated[Optional[int], typer.Option(help="The reference's seed (default: design.evaluate.seed).")] = None,
    baud: Annotated[int, typer.Option(help="Baud rate.")] = 921_600,
    force: Force = False,
) -> None:
    """Run a designed controller on the rig, host in the loop (protocol mode 3), and record it to MCAP.

    The reference is the evaluate stage's (seeded random trapezoids after a settling hold whose first
    design.evaluate.liftoff_s seconds ramp the elevation up from the lower stop); the
    figures printed are the seed's (MSE psi/phi over the scored part, V_E of the inputs), the
    host's compute time per step and the samples the device marked late. Ctrl-C stops cleanly."""
    import math

    from pipeline.config import load_profile, load_section, sizes_for
    from pipeline.control.on_rig import design_model, evaluation_reference, read_design, run_on_rig
    from pipeline.control.params import DesignParams

    for key, v in (("--duration", duration), ("--settle", settle)):
        if v is not None and not (math.isfinite(v) and v >= (1.0 if key == "--duration" else 0.0) and v <= 3600):
            raise OptionError(f"{key}: expected a number of seconds in [{1 if key == '--duration' else 0}, 3600], "
                              f"got {v}")
    if seed is not None and not 0 <= seed <= 2**32 - 1:
        raise OptionError(f"--seed: expected an integer in [0, {2**32 - 1}], got {seed}")
    if baud <= 0:
        raise OptionError(f"--baud: expected a baud rate > 0, got {baud}")
    check_output(out, force=force)
    doc = read_design(design, accepted=True)
    ev = (load_section(params, DesignParams) if params else DesignParams()).evaluate
    if duration is None:
        profile = load_profile(params) if params else "standard"
        duration = sizes_for(ev.sizes, profile, f"{params or 'defaults'}: design.evaluate").duration_s
    ts = float(doc["ts"])
    n = int(round(duration / ts))
    n_settle = int(round((settle if settle is not None else ev.settle_s) / ts))
    liftoff = min(int(round(ev.liftoff_s / ts)), n_settle)  # a shorter --settle shortens the lift-off ramp
    ref = evaluation_reference(n, n_settle, ts, ev.seed if seed is None else seed, ev.psi_range, ev.phi_range,
                               liftoff=liftoff)
    name = str(doc.get("controller"))
    control_model = design_model(doc, model)
    _err.print(f"running {name} (designed from the {str(doc.get('source')).replace('_', ' ')}) on {port}: "
               f"{n_settle * ts:g} s settling + {n * ts:g} s of reference, recording to {out}", highlight=False,
               markup=False)
    figures, res = run_on_rig(doc, control_model, port, out, ref, n_settle, name=f"{name}-host-loop",
                              metadata={"controller": name, "design": str(design), "source": str(doc.get("source"))},
                              force=force, baud=baud)
    typer.echo(f"{name}: MSE psi {figures['mse_psi']:.3e} phi {figures['mse_phi']:.3e} rad^2, V_E(du) "
               f"{figures['ve_um']:.3g} / {figures['ve_ut']:.3g}, {figures['step_ms']:.2f} ms per step on the host, "
               f"{figures['deadline_misses']} late samples, {figures['frames_lost']} frames lost -> {res.path}")


@app.command("deploy")
def deploy_cmd(
    bundle: Annotated[Path, typer.Argument(help="The bundle folder of the deploy stage (dist/bundle).")],
    port: Annotated[str, typer.Option("--port", "-p", help="Serial port of the rig (or the path sim-rig printed).")],
    controller: Annotated[Optional[str], typer.Option("--controller", "-c", help="lqi, polynomial or mpc (default: the bundle's only one, else lqi).")] = None,
    params: Annotated[Optional[Path], typer.Option(help="params.yaml whose deploy.thresholds the bundle's figures must meet (default: ./params.yaml if present, else the defaults).")] = None,
    baud: Annotated[int, typer.Option(help="Baud rate.")] = 921_600,
    force: Annotated[bool, typer.Option("--force", help="Deploy a controller whose accepted figures miss the thresholds; the device records that it was forced.")] = False,
) -> None:
    """Upload a verified bundle's controller to the rig and read back what the device runs.

    The bundle's manifest and file hashes are checked first (nothing from it is executed); the
    controller's image is uploaded over the protocol's parameter upload (chunked, CRC-checked,
    acknowledged), the device checks the whole image before it switches, and the digest it reports
    afterwards must be the bundle's. An interrupted upload leaves the device running its previous
    controller: run the command again. Run it with `rigtwin log` and a design of mode `deployed`."""
    from pipeline.config import load_section
    from pipeline.deploy.params import DeployParams
    from pipeline.deploy.to_rig import deploy_to_rig

    if baud <= 0:
        raise OptionError(f"--baud: expected a baud rate > 0, got {baud}")
    if controller is not None and controller not in ("lqi", "polynomial", "mpc"):
        raise OptionError(f"--controller: expected lqi, polynomial or mpc, got {controller!r}")
    if params is None and Path("params.yaml").is_file():
        params = Path("params.yaml")
    thresholds = (load_section(params, DeployParams) if params else DeployParams()).thresholds

    def progress(i: int, n: int) -> None:
        _err.print(f"uploading: chunk {i}/{n}", highlight=False, markup=False)

    res = deploy_to_rig(bundle, port, thresholds=thresholds, controller=controller, force=force, baud=baud,
                        progress=progress)
    if res.forced:
        _warn(f"{res.controller}: deployed with --force past the thresholds ({res.figures}); the device records it")
    up = res.upload
    typer.echo(f"deployed {res.controller} ({res.bytes} bytes, digest {res.digest[:16]}) to {port} "
               f"({up.device_id}) in {up.chunks} chunks, {up.seconds:.2f} s; the device reports the same digest"
               + (" (forced)" if res.forced else ""))


@app.command("report")
def report_cmd(
    root: Annotated[Path, typer.Option("--root", help="Project folder whose artefacts the report reads.")] = Path("."),
    out: Annotated[Optional[Path], typer.Option("-o", "--output", help="Page to write (default ROOT/reports/index.html, or ROOT/reports/compare.html with --compare).")] = None,
    compare: Annotated[Optional[tuple[str, str]], typer.Option("--compare", metavar="REV_A REV_B", help="Compare the metrics of two git revisions (commits, branches, DVC experiment refs) of ROOT.")] = None,
    force: Annotated[bool, typer.Option("--force", help="Replace an existing -o page (the default page is always regenerated).")] = False,
) -> None:
    """Write the validation report (reports/index.html), or a comparison page of two revisions."""
    page = out or root / "reports" / ("compare.html" if compare is not None else "index.html")
    check_output(page, force=force or out is None)
    if compare is not None:
        from pipeline.reports import build_comparison

        result = build_comparison(root, compare[0], compare[1], page)
    else:
        from pipeline.reports import build_report

        result = build_report(root, page)
    typer.echo(f"wrote {result.summary()}")


def main(argv: list[str] | None = None) -> None:
    """Console-script entry point: one-line errors unless ``--debug``."""
    args = sys.argv[1:] if argv is None else argv
    command = typer.main.get_command(app)
    try:
        command.main(args=args, prog_name="rigtwin", standalone_mode=True)
    except RigtwinError as exc:
        if "--debug" in args:
            raise
        _err.print(f"rigtwin: error: {exc}", highlight=False, markup=False, soft_wrap=True)
        sys.exit(2)
    except KeyboardInterrupt:
        _err.print("rigtwin: interrupted", highlight=False)
        sys.exit(130)


if __name__ == "__main__":
    main()
