"""Benchmark: one training epoch of seed 001's flight networks, the hand-written BPTT against autograd through ``step``.

For the Narendra (11-20-2) and the Memory Neuron (3-10-2) networks of the flight case, on the
simulated Lynx's two ±5 % longitudinal-cyclic steps (156 samples each, docs/flight.md), times one
epoch — the free-run loss over both records and its gradient — computed two ways in the same
process: ``step`` (autograd through the family's :meth:`step` in a loop, what
:func:`pipeline.flight.fit._run` does and what the pipeline did first) and ``fast``
(:func:`pipeline.flight.bptt.backward`, the training path since 2026-12-24: the recurrence and its
adjoint written out, their loops in numpy). One torch thread, float64, the median of ``--repeats``
epochs after one warm-up. Checks that both give the same loss and gradient. Then the same ``fast``
epoch with the loops compiled (:mod:`pipeline.flight.kernel`, ``recurrence.c`` built by gcc for
``-march=native``; ``compiled_ms``, ``compiled_ratio = fast_ms / compiled_ms``; ``null`` where it
cannot be built). Then three networks of the family (a training's three restarts) by
:func:`pipeline.flight.bptt.backward_members` in one call (``members3_ms``, the loops compiled where
they are) against three calls (``members_ratio``). ``--quick``: 5 repeats (< 1 minute). Prints a
table and, as the last line, one JSON object ``{"bench": "flight_fit", "cpu", "narx": {"step_ms",
"fast_ms", "ratio", "compiled_ms", "compiled_ratio", "members3_ms", "members_ratio"}, "mnn": {...}}``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np
import torch

from pipeline.flight import bptt, kernel
from pipeline.flight import fit as F
from pipeline.flight.params import FlightParams
from pipeline.plants.hover import simulate


def _cpu() -> str:
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _epoch_ms(model, fn, repeats: int) -> float:
    times = []
    for i in range(repeats + 1):
        model.zero_grad(set_to_none=True)
        t0 = time.perf_counter()
        fn()
        if i:
            times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times))


def _grads(model) -> list:
    return [p.grad.clone() for p in model.parameters()]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    repeats = 5 if a.quick else a.repeats
    torch.set_num_threads(1)
    recs = [simulate(name, None, seed) for seed, name in enumerate(("lon_step_p5", "lon_step_m5"))]
    train = [(r.controls["d_beta_pct"].reshape(-1, 1), np.stack([r.channels["q"], r.channels["theta"]], 1))
             for r in recs]
    params = FlightParams()
    k0 = F.start_index([(f, s.structure) for f, s in params.families.items()])
    names = {"inputs": ["d_beta_pct"], "outputs": ["q", "theta"]}
    result: dict = {"bench": "flight_fit", "cpu": _cpu(), "threads": 1, "repeats": repeats}
    print(f"{'family':8} {'step [ms/epoch]':>16} {'fast [ms/epoch]':>16} {'ratio':>7} {'compiled [ms]':>14} "
          f"{'ratio':>7} {'3 together [ms]':>16} {'vs 3 alone':>10}   ({result['cpu']})")
    for family, setup in params.families.items():
        torch.manual_seed(0)
        model = F.build_network(family, dict(setup.structure), names, 1 / 26, train).double()
        batches = F._tensors(train)
        normed = bptt.normalised(model, batches)
        slow = lambda: F._loss(model, batches, k0, False).backward()        # noqa: E731
        fast = lambda: bptt.backward(model, normed, k0)                      # noqa: E731
        model.zero_grad(set_to_none=True)
        slow()
        want = _grads(model)
        model.zero_grad(set_to_none=True)
        fast()
        assert all(torch.allclose(a, b, rtol=1e-10, atol=1e-14) for a, b in zip(_grads(model), want)), \
            "the two gradients differ"
        os.environ[kernel.ENV] = "numpy"              # the loops in numpy: what "fast" was when written
        kernel.loops.cache_clear()
        s_ms, f_ms = _epoch_ms(model, slow, repeats), _epoch_ms(model, fast, repeats)
        os.environ[kernel.ENV] = "auto"               # compiled where gcc builds recurrence.c
        kernel.loops.cache_clear()
        c_ms = None
        if kernel.loops() is not None:
            model.zero_grad(set_to_none=True)
            fast()
            assert all(torch.allclose(a, b, rtol=1e-10, atol=1e-14) for a, b in zip(_grads(model), want)), \
                "the compiled loops' gradient differs"
            c_ms = _epoch_ms(model, fast, repeats)
        one_ms = c_ms if c_ms is not None else f_ms
        members = [model]
        for seed in (1, 2):                           # restarts: the same structure, other initial weights
            torch.manual_seed(seed)
            members.append(F.build_network(family, dict(setup.structure), names, 1 / 26, train).double())

        def together() -> None:
            for m in members[1:]:
                m.zero_grad(set_to_none=True)
            bptt.backward_members(members, normed, k0)

        m_ms = _epoch_ms(model, together, repeats)
        result[family] = {"step_ms": s_ms, "fast_ms": f_ms, "ratio": s_ms / f_ms, "compiled_ms": c_ms,
                          "compiled_ratio": None if c_ms is None else f_ms / c_ms, "members3_ms": m_ms,
                          "members_ratio": 3 * one_ms / m_ms}
        compiled = "-" if c_ms is None else f"{c_ms:14.2f} {f_ms / c_ms:7.2f}"
        print(f"{family:8} {s_ms:16.1f} {f_ms:16.1f} {s_ms / f_ms:7.2f} {compiled:>22} {m_ms:16.1f} "
              f"{3 * one_ms / m_ms:10.2f}")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
