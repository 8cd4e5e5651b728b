"""Generated logs: one realisation of an experiment design on the nominal gray-box model, as MCAP.

Contract: :func:`write_generated_log` writes the file a rig recording of the design would be
(``/rig/sample``, ``/rig/reference``, ``/rig/event`` with the rig's layouts and the same metadata
records, docs/protocol.md) plus ``/sim/state``, the model's true nominal 6-state at every sample;
the recorded angles carry white noise of ``noise_std`` [deg] (seed 000: "the output of the
gray-box model is distorted by the white noise"), the controller sees the noise-free angles
(:func:`pipeline.experiments.closed_loop.nominal_closed_loop`). The noise is seeded by the
design's seed. The file is written through :class:`~pipeline.logs.writer.LogWriter` (atomic) with
``reproducible=True``: log times are simulated (:data:`SIM_EPOCH_NS` + k Ts), the ``rigtwin``
record carries no host, user, git revision or creation time, and chunks are cut by size only, so
the same design, parameters and code give a byte-identical file.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from pipeline.experiments.designs import Design, plan
from pipeline.logs.params import LogsParams
from pipeline.logs.writer import LogWriter
from pipeline.rig import streams as s
from pipeline.rig.protocol import SampleFlags

__all__ = ["SIM_EPOCH_NS", "write_generated_log"]

#: Log time of sample 0 of a generated log [ns since the Unix epoch]: simulated logs carry
#: simulated time (2000-01-01T00:00:00Z + k Ts), never the host's clock.
SIM_EPOCH_NS = 946_684_800 * 10**9


def write_generated_log(path: Path, design: Design, design_text: str, noise_std: tuple[float, float],
                        counts_per_rev: int, logs: LogsParams) -> int:
    """Write one realisation of ``design`` on the nominal model to ``path``; returns the samples."""
    from pipeline.experiments.closed_loop import nominal_closed_loop
    from pipeline.experiments.controller import DataCollectionController
    from pipeline.plants.base import dump_params
    from pipeline.plants.ce150 import CE150Nominal

    plant = CE150Nominal()
    ctrl = DataCollectionController(plant, design.ts)
    rng = np.random.default_rng([design.seed, 99])
    scale = counts_per_rev / (2 * math.pi)
    samples = 0
    t_epoch = SIM_EPOCH_NS
    with LogWriter(path, compression=logs.compression, chunk_size=logs.chunk_size,
                   flush_interval_s=logs.flush_interval_s, reproducible=True) as w:
        ch = w.add_fixed_stream(s.TOPIC_SAMPLE, s.SAMPLE)
        ch_ref = w.add_fixed_stream(s.TOPIC_REFERENCE, s.REFERENCE)
        ch_ev = w.add_json_stream(s.TOPIC_EVENT, s.EVENT)
        ch_state = w.add_fixed_stream(s.TOPIC_SIM_STATE, s.SIM_STATE)
        ch_exc = w.add_fixed_stream(s.TOPIC_EXCITATION, s.EXCITATION) if design.excitation.active else None
        segments = plan(design, plant.u_m_star)
        w.add_metadata("experiment", {"name": design.name, "mode": design.mode, "seed": str(design.seed),
                                      "ts": repr(design.ts), "segments": str(len(segments)),
                                      "samples_per_segment": str(design.samples_per_segment), "source": "generator",
                                      "noise_std_deg": f"{noise_std[0]},{noise_std[1]}"})
        w.add_metadata("plant", {"name": "ce150-nominal", "params_yaml": dump_params(plant.params)})
        w.add_metadata("device", {"firmware": "generator", "counts_per_rev_psi": str(counts_per_rev),
                                  "counts_per_rev_phi": str(counts_per_rev), "psi_zero_count": "0",
                                  "phi_zero_count": "0", "ts_us": str(int(round(design.ts * 1e6)))})
        w.add_attachment(f"{design.name}.yaml", design_text.encode(), "application/yaml", log_time_ns=t_epoch)
        std = np.radians(noise_std)
        for seg in segments:
            flags = (SampleFlags.RUNNING | (SampleFlags.PSI_LOCKED if seg.lock_psi is not None else 0)
                     | (SampleFlags.PHI_LOCKED if seg.lock_phi is not None else 0))
            n = len(seg.psi_ref)
            noise = rng.standard_normal((n, 2)) * std
            X, U = nominal_closed_loop(plant, ctrl, seg.psi_ref, seg.phi_ref, design.ts, mode=seg.mode,
                                       u_fixed=seg.u_fixed or 0.0, lock_psi=seg.lock_psi, lock_phi=seg.lock_phi,
                                       excitation=seg.excitation)
            w.write(ch_ev, t_epoch, s.EVENT.encode({"kind": "start", "detail": f"generated segment {seg.index}",
                                                    "k": 0, "segment": seg.index, "count": n}))
            for k in range(n):
                t_ns = t_epoch + int(round(k * design.ts * 1e9))
                psi, phi = float(X[k, 1]) + float(noise[k, 0]), float(X[k, 5]) + float(noise[k, 1])
                pr, fr = float(seg.psi_ref[k]), float(seg.phi_ref[k])
                u_m, u_t = float(U[k, 0]), float(U[k, 1])
                w.write(ch_ref, t_ns, s.REFERENCE.encode_values(k, seg.index, pr, fr), sequence=k)
                exc = seg.excitation
                if exc is not None and (k == 0 or (exc[k] != exc[k - 1]).any()):
                    w.write(ch_exc, t_ns, s.EXCITATION.encode_values(k, seg.index, *map(float, exc[k])), sequence=k)
                w.write(ch, t_ns, s.SAMPLE.encode_values(
                    k, seg.index, int(flags), k * design.ts, psi, phi, int(round(psi * scale)),
                    int(round(phi * scale)), u_m, u_t, pr, fr), sequence=k)
                w.write(ch_state, t_ns, s.SIM_STATE.encode_values(k, seg.index, *map(float, X[k])), sequence=k)
            samples += n
            w.write(ch_ev, t_epoch + int(round(n * design.ts * 1e9)),
                    s.EVENT.encode({"kind": "stop", "detail": "completed", "k": n - 1, "segment": seg.index, "count": n}))
    return samples
