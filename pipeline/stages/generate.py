"""Stage ``generate``: the gray-box model as data generator (seed paper 000, submodule A1).

``python -m pipeline.stages.generate PARAMS OUT_DIR``

The nominal CE 150 gray-box model (:class:`~pipeline.plants.ce150.CE150Nominal`) runs in closed
loop with the data-collection controller on the random trapezoidal references of each design in
``generate.designs`` (seed 000's three experiments: ``interactions`` — both axes — and
``elevation`` / ``azimuth`` with the other axis locked, as on the rig); white
noise (``generate.noise_std_deg``) is added to the recorded angles (seed paper: "the output of
the gray-box model is distorted by the white noise"). The controller itself sees the noise-free
angles: the stand-in controller amplifies measurement noise (about 39 MU per rad, docs/plants.md),
so feeding it 0.3-0.6 deg of noise would make its inputs jitter by ~0.25 MU, which no real rig
run shows. Each realisation is one MCAP file ``OUT_DIR/gen_<design>_NNN.mcap`` with the
rig's topics (``/rig/sample``, ``/rig/reference``, ``/rig/event``) plus ``/sim/state``, the
model's true state (nominal 6-state form) at every sample. Sizes (number of logs, duration) come
from ``generate.sizes[profile]`` (logs per design).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time
from pathlib import Path

import numpy as np

from pipeline.config import GenerateParams, LogsParams, load_profile, load_section, sizes_for
from pipeline.experiments.designs import Design, load_design, plan
from pipeline.logs.writer import LogWriter
from pipeline.rig import streams as s
from pipeline.stages.common import run_stage

__all__ = ["generate_log", "main"]

RUNNING, PSI_LOCKED, PHI_LOCKED = 1, 2, 4  # SampleFlags (docs/protocol.md)


def generate_log(path: Path, design: Design, design_text: str, noise_std: tuple[float, float],
                 counts_per_rev: int, logs: LogsParams) -> int:
    """Write one realisation of ``design`` on the nominal model to ``path``; returns samples."""
    from pipeline.experiments.controller import DataCollectionController
    from pipeline.plants.base import dump_params
    from pipeline.plants.ce150 import CE150Nominal

    plant = CE150Nominal()
    ctrl = DataCollectionController(plant, design.ts)
    rng = np.random.default_rng([design.seed, 99])
    scale = counts_per_rev / (2 * math.pi)
    samples = 0
    t_epoch = time.time_ns()
    with LogWriter(path, compression=logs.compression, chunk_size=logs.chunk_size,
                   flush_interval_s=logs.flush_interval_s) as w:
        ch = w.add_fixed_stream(s.TOPIC_SAMPLE, s.SAMPLE)
        ch_ref = w.add_fixed_stream(s.TOPIC_REFERENCE, s.REFERENCE)
        ch_ev = w.add_json_stream(s.TOPIC_EVENT, s.EVENT)
        ch_state = w.add_fixed_stream(s.TOPIC_SIM_STATE, s.SIM_STATE)
        segments = plan(design, plant.u_m_star)
        w.add_metadata("experiment", {"name": design.name, "mode": design.mode, "seed": str(design.seed),
                                      "ts": repr(design.ts), "segments": str(len(segments)),
                                      "samples_per_segment": str(design.samples_per_segment), "source": "generator",
                                      "noise_std_deg": f"{noise_std[0]},{noise_std[1]}"})
        w.add_metadata("plant", {"name": "ce150-nominal", "params_yaml": dump_params(plant.params)})
        w.add_metadata("device", {"firmware": "generator", "counts_per_rev_psi": str(counts_per_rev),
                                  "counts_per_rev_phi": str(counts_per_rev), "psi_zero_count": "0",
                                  "phi_zero_count": "0", "ts_us": str(int(round(design.ts * 1e6)))})
        w.add_attachment(f"{design.name}.yaml", design_text.encode(), "application/yaml")
        std = np.radians(noise_std)
        for seg in segments:
            x = plant.initial_state()
            if seg.lock_psi is not None:  # 'azimuth': the elevation is held at the lock angle
                x[1] = seg.lock_psi
            if seg.lock_phi is not None:  # 'elevation': the azimuth is held
                x[5] = seg.lock_phi
            ctrl.reset()
            flags = (RUNNING | (PSI_LOCKED if seg.lock_psi is not None else 0)
                     | (PHI_LOCKED if seg.lock_phi is not None else 0))
            n = len(seg.psi_ref)
            noise = rng.standard_normal((n, 2)) * std
            w.write(ch_ev, t_epoch, s.EVENT.encode({"kind": "start", "detail": f"generated segment {seg.index}",
                                                    "k": 0, "segment": seg.index, "count": n}))
            for k in range(n):
                t_ns = t_epoch + int(round(k * design.ts * 1e9))
                psi_true, phi_true = map(float, plant.output(x))
                psi, phi = psi_true + float(noise[k, 0]), phi_true + float(noise[k, 1])
                pr, fr = float(seg.psi_ref[k]), float(seg.phi_ref[k])
                u_m, u_t = ctrl.step(psi_true, phi_true, pr, fr, seg.mode, seg.u_fixed or 0.0)
                w.write(ch_ref, t_ns, s.REFERENCE.encode_values(k, seg.index, pr, fr), sequence=k)
                w.write(ch, t_ns, s.SAMPLE.encode_values(
                    k, seg.index, flags, k * design.ts, psi, phi, int(round(psi * scale)), int(round(phi * scale)),
                    u_m, u_t, pr, fr), sequence=k)
                w.write(ch_state, t_ns, s.SIM_STATE.encode_values(k, seg.index, *map(float, x)), sequence=k)
                x = plant.step(x, np.array([u_m, u_t]), design.ts, lock_psi=seg.lock_psi, lock_phi=seg.lock_phi)
            samples += n
            w.write(ch_ev, t_epoch + int(round(n * design.ts * 1e9)),
                    s.EVENT.encode({"kind": "stop", "detail": "completed", "k": n - 1, "segment": seg.index, "count": n}))
    return samples


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pipeline.stages.generate", description=__doc__.splitlines()[0])
    ap.add_argument("params", type=Path)
    ap.add_argument("out_dir", type=Path)
    args = ap.parse_args(argv)

    def body() -> None:
        gen: GenerateParams = load_section(args.params, "generate")
        logs: LogsParams = load_section(args.params, "logs")
        profile = load_profile(args.params)
        sizes = sizes_for(gen.sizes, profile, f"{args.params}: generate")
        args.out_dir.mkdir(parents=True, exist_ok=True)
        total = 0
        t0 = time.perf_counter()
        for d_i, name in enumerate(gen.designs):
            base, text = load_design(name)
            for i in range(sizes.logs):
                design = dataclasses.replace(base, seed=gen.seed + 1000 * d_i + i, duration_s=sizes.duration_s)
                path = args.out_dir / f"gen_{base.name}_{i:03d}.mcap"
                n = generate_log(path, design, text, gen.noise_std_deg, gen.counts_per_rev, logs)
                total += n
                print(f"generate: {path} ({n} samples)", flush=True)
        print(f"generate: {sizes.logs * len(gen.designs)} logs, {total} samples in {time.perf_counter() - t0:.1f} s "
              f"(profile {profile})")

    return run_stage("generate", body)


if __name__ == "__main__":
    sys.exit(main())
