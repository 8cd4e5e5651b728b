"""Small helpers for tests: write example logs with the real writer; build a C test program (the
compiled kernels' harnesses, here and cross-compiled for aarch64 to run under qemu)."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np

from pipeline.logs.conventions import fixed_stream, json_stream
from pipeline.logs.writer import LogWriter

SAMPLE = fixed_stream(
    "rigtwin_msgs/msg/TestSample",
    [("t", "float64", "s"), ("psi", "float64", "rad"), ("phi", "float64", "rad"),
     ("u_m", "float64", "1"), ("flags", "uint8"), ("count", "int32")],
)
#: The aarch64 cross-compiler and the qemu user-mode emulator, where they are installed (.ci/run
#: installs them): the compiled kernels' aarch64 builds are run under emulation.
CROSS_AARCH64 = shutil.which("aarch64-linux-gnu-gcc")
QEMU_AARCH64 = shutil.which("qemu-aarch64")


def build_c_program(cc: str, out: Path, sources: list[Path], *flags: str) -> Path:
    """Compile ``sources`` into the program ``out`` with ``cc`` (-O3, gnu11, every warning an error) and
    ``flags`` (``-march=...``, ``-static``); raises CalledProcessError with the compiler's output."""
    subprocess.run([cc, "-O3", "-fno-math-errno", "-std=gnu11", "-Wall", "-Wextra", "-Werror", *flags, "-o", str(out),
                    *(str(s) for s in sources), "-lm"], check=True, capture_output=True, text=True, timeout=120)
    return out


EVENT = json_stream("rigtwin_msgs/Event", {"kind": {"type": "string"}, "k": {"type": "integer"}})


def write_example(path: Path, n: int = 100, *, chunk_size: int = 1024 * 1024, compression: str = "zstd",
                  seed: int = 0, events_every: int = 10) -> dict[str, np.ndarray]:
    """A log with a fixed-layout /rig/sample stream and a JSON /rig/event stream."""
    rng = np.random.default_rng(seed)
    cols = {
        "t": np.arange(n) * 0.01,
        "psi": rng.standard_normal(n),
        "phi": rng.standard_normal(n),
        "u_m": rng.uniform(0, 1, n),
        "flags": rng.integers(0, 256, n).astype(np.uint8),
        "count": rng.integers(-(2**31), 2**31 - 1, n).astype(np.int32),
    }
    times = (np.arange(n, dtype=np.uint64) * 10_000_000) + 1_000_000_000
    with LogWriter(path, chunk_size=chunk_size, compression=compression) as w:
        s = w.add_fixed_stream("/rig/sample", SAMPLE)
        e = w.add_json_stream("/rig/event", EVENT)
        w.add_metadata("experiment", {"name": "test", "seed": str(seed)})
        w.add_attachment("design.yaml", b"name: test\n", "application/yaml")
        for i in range(n):
            w.write(s, int(times[i]), SAMPLE.encode(**{k: v[i] for k, v in cols.items()}), sequence=i)
            if events_every and i % events_every == 0:
                w.write(e, int(times[i]), EVENT.encode({"kind": "tick", "k": i}), sequence=i)
    return {"log_time_ns": times, **cols}


STATES = ("omega_m", "psi", "dpsi", "omega_t", "dphi", "phi")


def write_splits(root: Path, n: int = 400, runs: int = 2, seed: int = 0,
                 experiments: tuple[str, ...] = ("interactions", "elevation")) -> Path:
    """``root/{generated,rig}/{train,val,test}.parquet`` as the split stage writes them (columns
    experiment, run, k, t, psi, phi, u_m, u_t, x_<state>): closed-loop runs of the nominal model
    with the true state as the "reconstructed" one (rig: the same with other seeds); run ``r`` is
    labelled ``experiments[r % len(experiments)]``. Returns ``root``."""
    import polars as pl

    from pipeline.datasets.dataset import Dataset
    from pipeline.estimation.synthetic import nominal_run

    for s_i, source in enumerate(("generated", "rig")):
        for p_i, part in enumerate(("train", "val", "test")):
            frames = []
            for r in range(runs):
                run = nominal_run(n, seed=seed + 100 * s_i + 10 * p_i + r)
                frames.append(run.frame(f"{part}{r}", experiments[r % len(experiments)]))
            ds = Dataset.from_frame(pl.concat(frames), run.ts, inputs=("u_m", "u_t"), outputs=("psi", "phi"))
            (root / source).mkdir(parents=True, exist_ok=True)
            ds.to_parquet(root / source / f"{part}.parquet")
    return root


def tiny_params(generate_s: float) -> dict:
    """The repository's params.yaml with the smallest data sizes (profile quick): the pipeline's
    method on seconds of data — ``generate_s`` seconds per generated segment, a few seconds of
    rig time per experiment, split blocks small enough that every split gets some."""
    import yaml

    params = yaml.safe_load((Path(__file__).resolve().parents[1] / "params.yaml").read_text())
    params["profile"] = "quick"
    params["generate"]["sizes"]["quick"] = {"logs": 1, "duration_s": generate_s}
    params["record"]["sizes"]["quick"] = {"duration_s": {"interactions": 6, "elevation": 4, "azimuth": 2}}
    params["split"]["block_s"] = 1.5  # seconds of data: small blocks so that every split gets some
    params["split"]["guard_s"] = 0.2
    params["validate"]["burn_in_s"] = 0.25  # test pieces of ~1.5 s: the causal start's burn-in must leave starts
    params["identify"]["burn_in_s"] = 0.0  # the identification's 1 s windows need every second of these short pieces
    return params
