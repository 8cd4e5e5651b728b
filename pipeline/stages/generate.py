"""Stage ``generate``: the gray-box model as data generator (seed paper 000, submodule A1).

``python -m pipeline.stages.generate PARAMS OUT_DIR``

The nominal CE 150 gray-box model (:class:`~pipeline.plants.ce150.CE150Nominal`) runs in closed
loop (:func:`pipeline.experiments.generated.write_generated_log`) with the data-collection controller on the random trapezoidal references of each design in
``generate.designs`` (seed 000's three experiments: ``interactions`` — both axes — and
``elevation`` / ``azimuth`` with the other axis locked, as on the rig); white
noise (``generate.noise_std_deg``) is added to the recorded angles (seed paper: "the output of
the gray-box model is distorted by the white noise"). The controller itself sees the noise-free
angles: the stand-in controller amplifies measurement noise (about 39 MU per rad, docs/plants.md),
so feeding it 0.3-0.6 deg of noise would make its inputs jitter by ~0.25 MU, which no real rig
run shows. Each realisation is one MCAP file ``OUT_DIR/gen_<design>_NNN.mcap`` with the
rig's topics (``/rig/sample``, ``/rig/reference``, ``/rig/event``) plus ``/sim/state``, the
model's true state (nominal 6-state form) at every sample. Sizes (number of logs, duration) come
from ``generate.sizes[profile]`` (logs per design). Every value (the designs included) is checked
before ``OUT_DIR`` is made: a bad one writes nothing.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from pipeline.config import load_profile, load_section, load_sized
from pipeline.errors import ConfigError
from pipeline.experiments.designs import Design, load_design
from pipeline.experiments.generated import write_generated_log
from pipeline.experiments.params import GenerateParams
from pipeline.logs.params import LogsParams
from pipeline.stages.common import stage_main

__all__ = ["Paths", "main", "run"]


@dataclass(frozen=True)
class Paths:
    out_dir: Path


def _designs(params: Path, gen: GenerateParams, duration_s: float) -> list[tuple[Design, str]]:
    """Every design of ``generate.designs``, checked before anything is written: it loads, its name
    (the logs' file names) is not another's, and ``duration_s`` gives it at least 2 samples."""
    designs, seen = [], {}
    for i, name in enumerate(gen.designs):
        key = f"{params}: generate.designs[{i}]"
        try:
            design, text = load_design(name)
        except ConfigError as exc:
            raise ConfigError(f"{key}: {exc}") from None
        if design.name in seen:
            raise ConfigError(f"{key}: expected a design whose name is not another's (file names "
                              f"gen_<name>_NNN.mcap), got {name!r}, named {design.name!r} as {seen[design.name]!r}")
        seen[design.name] = name
        if dataclasses.replace(design, duration_s=duration_s).samples_per_segment < 2:
            raise ConfigError(f"{params}: generate.sizes.{load_profile(params)}.duration_s: expected at least 2 "
                              f"samples of design {design.name!r} (ts {design.ts:g} s), got {duration_s!r}")
        designs.append((design, text))
    return designs


def run(params: Path, paths: Paths) -> None:
    gen, sizes = load_sized(params, GenerateParams)
    logs = load_section(params, LogsParams)
    designs = _designs(params, gen, sizes.duration_s)
    paths.out_dir.mkdir(parents=True, exist_ok=True)
    total, t0 = 0, time.perf_counter()
    for d_i, (base, text) in enumerate(designs):
        for i in range(sizes.logs):
            design = dataclasses.replace(base, seed=gen.seed + 1000 * d_i + i, duration_s=sizes.duration_s)
            path = paths.out_dir / f"gen_{base.name}_{i:03d}.mcap"
            n = write_generated_log(path, design, text, gen.noise_std_deg, gen.counts_per_rev, logs)
            total += n
            print(f"generate: {path} ({n} samples)", flush=True)
    print(f"generate: {sizes.logs * len(gen.designs)} logs, {total} samples in {time.perf_counter() - t0:.1f} s "
          f"(profile {load_profile(params)})")


def main(argv: list[str] | None = None) -> int:
    return stage_main("generate", __doc__, run, Paths, argv)


if __name__ == "__main__":
    sys.exit(main())
