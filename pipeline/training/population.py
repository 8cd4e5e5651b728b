"""Train a population of small MLPs at once (hyperparameter tuning): one GEMM per layer for all.

:class:`Population` holds ``N`` MLPs ``n_in -> hidden... -> n_out`` of the same depth and
activation; their widths may differ (every layer is padded to the widest model). All models see
the **same minibatch order** (one data order per population, by design), which is
what makes the layout below fast:

* activations live as ``(N, H, B)`` — per model, units by samples, contiguous;
* the first layer reads the shared input, so it is **one** matrix product for all models:
  ``Z0 (N*H0, B) = W0 (N*H0, n_in + 1) @ [x, 1]^T`` (the bias is the last column of ``W0``);
  its weight gradient is one product too, ``dW0 = dZ0 @ [x, 1]``;
* the later layers are batched products over ``N`` (``torch.baddbmm`` / ``bmm``) of contiguous
  per-model blocks;
* backward is written out (no autograd graph): ``sigmoid_backward``/``tanh_backward`` fuse the
  activation derivative into one pass; every gradient is written straight into one flat
  gradient buffer, and Adam (the update of :class:`torch.optim.Adam`, per-model lr) is a handful
  of element-wise operations on the flat parameter buffer.

Padding is exact: padded units keep zero outgoing weights because their gradient entries are
masked to zero, so they never influence an output and their incoming weights get zero gradient
(a test checks the population against the models trained one by one to 1e-6).

Two implementations of the step (``kernel``): ``"torch"`` is the layout above, one PyTorch
operation at a time over all models' activations (memory-bound: each operation streams the whole
``(N, H, B)`` block); ``"native"`` is ``population_kernel.c`` (built with gcc on first use,
:mod:`pipeline.training.native`), which runs the same forward, backward and Adam step **one model
at a time with everything in the core's cache**, on the true widths only (padding costs nothing)
and over threads by model (``torch.get_num_threads()``; results do not depend on the thread
count). ``"auto"`` (default) takes ``native`` for float32 on the CPU when it builds and measured
faster than the torch path on this machine (:mod:`pipeline.training.kernel_choice`), else torch;
float64 and CUDA always run the torch path. ``kernel`` may also be a
:class:`~pipeline.training.native.PopulationKernel` (a build for another ``-march`` target).
Both agree to float32 rounding (tests).

Loss: each model's mean squared error over the batch and outputs (``torch.nn.MSELoss``); the
models' losses are independent (the gradient of model ``i`` is the one it would get alone).
:meth:`Population.select` keeps a subset of the models with their Adam state (for successive
halving and for models that reached their epoch budget) and trims the padding to the survivors.
:func:`fit_single` is the one-at-a-time reference (``nn.Sequential`` + ``torch.optim.Adam`` on the
same data order); ``benchmarks/tuning.py`` times the two against each other.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import torch
from torch import nn

from pipeline.errors import ConfigError
from pipeline.training.errors import TrainingError

if TYPE_CHECKING:
    from pipeline.training.native import PopulationKernel

__all__ = ["Population", "fit_population", "fit_single", "with_ones", "ACTIVATIONS", "KERNELS", "batch_orders",
           "resolve_kernel_name"]

#: Activation name -> (in-place function, backward from output, module class, backward with out=).
ACTIVATIONS = {
    "sigmoid": (torch.sigmoid_, torch.ops.aten.sigmoid_backward, nn.Sigmoid, torch.ops.aten.sigmoid_backward.grad_input),
    "tanh": (torch.tanh_, torch.ops.aten.tanh_backward, nn.Tanh, torch.ops.aten.tanh_backward.grad_input),
}


def _widths(hidden: Sequence[Sequence[int]]) -> list[tuple[int, ...]]:
    out = [tuple(int(w) for w in ((h,) if isinstance(h, int) else h)) for h in hidden]
    if not out:
        raise ConfigError("population: hidden: expected at least one model")
    depths = {len(w) for w in out}
    if len(depths) != 1 or 0 in depths:
        raise ConfigError(f"population: hidden: every model needs the same number (>= 1) of hidden layers, "
                          f"got depths {sorted(depths)}; make one population per depth")
    if any(w < 1 for ws in out for w in ws):
        raise ConfigError("population: hidden: widths must be >= 1")
    return out


def batch_orders(seed: int) -> torch.Generator:
    """The generator of a population's data order: epoch ``e`` uses the ``e``-th
    ``torch.randperm(n_samples, generator=g)`` of ``g = torch.Generator().manual_seed(seed)``."""
    return torch.Generator().manual_seed(int(seed))


class Population:
    """``N`` MLPs with padded, stacked weights in one flat buffer (see the module docstring).

    ``hidden``: one list of widths per model (all of the same depth). Model ``i`` is initialised
    like ``nn.Linear`` (uniform in ``±1/sqrt(fan_in)`` of its true fan-in) from
    ``torch.Generator().manual_seed(seeds[i])``. ``lr``: one learning rate or one per model.
    """

    def __init__(self, n_in: int, hidden: Sequence[Sequence[int]], n_out: int, activation: str = "sigmoid", *,
                 seeds: Sequence[int] | None = None, lr: float | Sequence[float] = 1e-3,
                 betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8,
                 dtype: torch.dtype = torch.float32, device: str | torch.device = "cpu",
                 kernel: str | PopulationKernel = "auto") -> None:
        if n_in < 1 or n_out < 1:
            raise ConfigError(f"population: expected n_in, n_out >= 1, got {n_in}, {n_out}")
        if activation not in ACTIVATIONS:
            raise ConfigError(f"population: activation: expected one of {sorted(ACTIVATIONS)}, got {activation!r}")
        self.widths = _widths(hidden)
        n = len(self.widths)
        seeds = list(range(n)) if seeds is None else [int(s) for s in seeds]
        if len(seeds) != n:
            raise ConfigError(f"population: seeds: expected {n}, got {len(seeds)}")
        self.n_in, self.n_out, self.activation = int(n_in), int(n_out), activation
        self.betas, self.eps, self.step_count = betas, float(eps), 0
        self.dtype, self.device = dtype, torch.device(device)
        self.native = _resolve_kernel(kernel, dtype, self.device, len(self.widths[0]))
        self._allocate(self._lr_list(lr, n))
        with torch.no_grad():
            for i, ws in enumerate(self.widths):
                true = [n_in, *ws, n_out]
                gen = torch.Generator().manual_seed(seeds[i])
                for l in range(len(true) - 1):
                    k = 1.0 / math.sqrt(true[l])
                    w = (torch.rand(true[l + 1], true[l], generator=gen, dtype=torch.float64) * 2 - 1) * k
                    b = (torch.rand(true[l + 1], generator=gen, dtype=torch.float64) * 2 - 1) * k
                    self._set_layer(l, i, w, b)

    # --- storage --------------------------------------------------------------------------
    @property
    def n_models(self) -> int:
        return len(self.widths)

    @staticmethod
    def _lr_list(lr: float | Sequence[float], n: int) -> list[float]:
        lrs = [float(lr)] * n if isinstance(lr, (int, float)) else [float(v) for v in lr]
        if len(lrs) != n or not all(v >= 0 and math.isfinite(v) for v in lrs):
            raise ConfigError(f"population: lr: expected one float >= 0 or {n} of them, got {lr!r}")
        return lrs

    def _allocate(self, lrs: list[float]) -> None:
        """Flat buffers and the per-layer views: layer 0 ``W0`` (N, H0, n_in + 1) (bias last);
        layer l >= 1 ``W`` (N, O_l, I_l) and ``b`` (N, O_l, 1)."""
        n, depth = self.n_models, len(self.widths[0])
        self.pad = [max(w[l] for w in self.widths) for l in range(depth)]
        sizes = [self.n_in, *self.pad, self.n_out]
        shapes: list[tuple[int, ...]] = [(n, sizes[1], sizes[0] + 1)]
        for l in range(1, depth + 1):
            shapes += [(n, sizes[l + 1], sizes[l]), (n, sizes[l + 1], 1)]
        self._shapes = shapes
        total = sum(math.prod(s) for s in shapes)
        kw = dict(dtype=self.dtype, device=self.device)
        self.flat = torch.zeros(total, **kw)
        self.grad = torch.zeros(total, **kw)
        self.m = torch.zeros(total, **kw)
        self.v = torch.zeros(total, **kw)
        self.params, self.grads = self._views(self.flat), self._views(self.grad)
        self._ws: dict[int, tuple[list[torch.Tensor], list[torch.Tensor]]] = {}
        # per-element lr and the 0/1 mask of real (not padded) entries
        self.lr_flat = torch.empty(total, **kw)
        mask = torch.zeros(total, **kw)
        masks = self._views(mask)
        lr_views = self._views(self.lr_flat)
        for i, ws in enumerate(self.widths):
            true = [self.n_in, *ws, self.n_out]
            masks[0][i, :true[1], :true[0]] = 1
            masks[0][i, :true[1], sizes[0]] = 1  # the bias column
            for l in range(1, depth + 1):
                masks[2 * l - 1][i, :true[l + 1], :true[l]] = 1
                masks[2 * l][i, :true[l + 1]] = 1
            for view in lr_views:
                view[i] = lrs[i]
        self.lrs = lrs
        self.mask = None if bool(mask.all()) else mask  # no padding: nothing to mask
        if self.native is not None:  # the compiled kernel's view of the sizes (it reads true widths only)
            self._k_pad = torch.tensor(self.pad, dtype=torch.int32)
            self._k_widths = torch.tensor(self.widths, dtype=torch.int32).reshape(n, depth).contiguous()
            self._k_lr = torch.tensor(lrs, dtype=torch.float32)
            self._k_loss = torch.empty(n, dtype=torch.float32)
            self._k_work: dict[tuple[int, int], torch.Tensor] = {}

    def _views(self, buf: torch.Tensor) -> list[torch.Tensor]:
        out, off = [], 0
        for s in self._shapes:
            size = math.prod(s)
            out.append(buf[off:off + size].view(s))
            off += size
        return out

    def _set_layer(self, l: int, i: int, w: torch.Tensor, b: torch.Tensor) -> None:
        """Model ``i``'s layer ``l``: w (out, in), b (out,) of its true sizes."""
        o, k = w.shape
        if l == 0:
            self.params[0][i, :o, :k] = w.to(self.dtype)
            self.params[0][i, :o, self.n_in] = b.to(self.dtype)
        else:
            self.params[2 * l - 1][i, :o, :k] = w.to(self.dtype)
            self.params[2 * l][i, :o, 0] = b.to(self.dtype)

    def layer(self, l: int, i: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Model ``i``'s layer ``l`` as (weight (out, in), bias (out,)) of its true sizes (copies)."""
        true = [self.n_in, *self.widths[i], self.n_out]
        o, k = true[l + 1], true[l]
        if l == 0:
            return self.params[0][i, :o, :k].clone(), self.params[0][i, :o, self.n_in].clone()
        return self.params[2 * l - 1][i, :o, :k].clone(), self.params[2 * l][i, :o, 0].clone()

    def extract(self, i: int) -> nn.Sequential:
        """Model ``i`` as an ``nn.Sequential`` of ``nn.Linear`` layers of its true widths (a copy)."""
        true = [self.n_in, *self.widths[i], self.n_out]
        layers: list[nn.Module] = []
        for l in range(len(true) - 1):
            lin = nn.Linear(true[l], true[l + 1], dtype=self.dtype, device=self.device)
            w, b = self.layer(l, i)
            with torch.no_grad():
                lin.weight.copy_(w)
                lin.bias.copy_(b)
            layers.append(lin)
            if l < len(true) - 2:
                layers.append(ACTIVATIONS[self.activation][2]())
        return nn.Sequential(*layers)

    def select(self, keep: Sequence[int]) -> None:
        """Keep only models ``keep`` (in that order), with their weights and Adam moments; the
        padding shrinks to the widest survivor."""
        keep = [int(k) for k in keep]
        if not keep or any(not 0 <= k < self.n_models for k in keep):
            raise ConfigError(f"population: select: expected indices in [0, {self.n_models}), got {keep}")
        old = [self._views(buf) for buf in (self.flat, self.m, self.v)]
        self.widths = [self.widths[k] for k in keep]
        self._allocate([self.lrs[k] for k in keep])  # new buffers and views
        idx = torch.tensor(keep, device=self.device)
        for views, new_buf in zip(old, (self.flat, self.m, self.v)):
            for src, dst in zip(views, self._views(new_buf)):
                # trailing padding is trimmed; layer 0's bias column stays at index n_in
                dst.copy_(src.index_select(0, idx)[:, : dst.shape[1], : dst.shape[2]])

    # --- compute --------------------------------------------------------------------------
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Outputs (N, B, n_out) for x (B, n_in) shared by all models or (N, B, n_in) per model."""
        act = ACTIVATIONS[self.activation][0]
        depth = len(self.pad)
        if x.dim() == 2:
            x = x.expand(self.n_models, *x.shape)
        w0 = self.params[0]  # (N, H0, n_in + 1), the bias last
        with torch.no_grad():
            h = act(torch.baddbmm(w0[:, :, -1:], w0[:, :, :-1], x.transpose(1, 2)))  # (N, H0, B)
            for l in range(1, depth + 1):
                z = torch.baddbmm(self.params[2 * l], self.params[2 * l - 1], h)  # (N, O_l, B)
                h = act(z) if l < depth else z
        return h.transpose(1, 2)

    def _workspace(self, B: int) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
        """Activation and gradient buffers for batches of ``B`` samples, allocated once: a fresh
        megabyte-sized tensor per operation costs as much as the operation (page faults)."""
        ws = self._ws.get(B)
        if ws is None:
            kw = dict(dtype=self.dtype, device=self.device)
            n, sizes = self.n_models, [*self.pad, self.n_out]
            acts = [torch.empty(n, o, B, **kw) for o in sizes]
            das = [torch.empty(n, o, B, **kw) for o in self.pad]
            ws = self._ws[B] = (acts, das)
        return ws

    def train_step(self, xa: torch.Tensor, yt: torch.Tensor, mt: torch.Tensor | None = None) -> torch.Tensor:
        """One Adam step of every model on the batch ``xa`` (B, n_in + 1) (last column 1) ->
        ``yt`` (n_out, B); ``mt`` (n_out, B) 0/1 drops target entries (zero error). Returns each
        model's batch MSE before the step (N,)."""
        if self.native is not None:  # the kernel reads raw float32 memory: convert and lay out first
            x = xa.T.to(self.dtype).contiguous()
            yt, mt = yt.to(self.dtype).contiguous(), None if mt is None else mt.to(self.dtype).contiguous()
            return self._native_step(x, yt, mt, 0, xa.shape[0], xa.shape[0]).clone()
        n, depth = self.n_models, len(self.pad)
        act, act_bw = ACTIVATIONS[self.activation][0], ACTIVATIONS[self.activation][3]
        B = xa.shape[0]
        acts, das = self._workspace(B)
        rows = n * self.pad[0]
        torch.mm(self.params[0].view(rows, self.n_in + 1), xa.T, out=acts[0].view(rows, B))
        act(acts[0])                                                 # (N, H0, B)
        for l in range(1, depth + 1):
            torch.baddbmm(self.params[2 * l], self.params[2 * l - 1], acts[l - 1], out=acts[l])  # (N, O_l, B)
            if l < depth:
                act(acts[l])
        err = acts[-1].sub_(yt)                                      # (N, n_out, B), in place
        if mt is not None:
            err.mul_(mt)
        loss = err.pow(2).mean(dim=(1, 2))                           # (N,)
        d = err.mul_(2.0 / (B * self.n_out))                         # dLoss/dOut
        for l in range(depth, 0, -1):
            a_prev = acts[l - 1]                                     # (N, I_l, B)
            torch.bmm(d, a_prev.transpose(1, 2), out=self.grads[2 * l - 1])
            torch.sum(d, dim=2, keepdim=True, out=self.grads[2 * l])
            da = das[l - 1]
            torch.bmm(self.params[2 * l - 1].transpose(1, 2), d, out=da)   # (N, I_l, B)
            d = act_bw(da, a_prev, grad_input=da)                    # activation derivative, in place
        torch.mm(d.view(rows, B), xa, out=self.grads[0].view(rows, self.n_in + 1))
        if self.mask is not None:
            self.grad.mul_(self.mask)
        self._adam()
        return loss

    def _native_step(self, x: torch.Tensor, yt: torch.Tensor, mt: torch.Tensor | None, b0: int, b1: int,
                     ld: int) -> torch.Tensor:
        """The compiled kernel's step on columns ``b0:b1`` of the feature-major x (n_in + 1, ld),
        yt and mt (n_out, ld); returns the loss buffer (reused by the next step)."""
        threads = max(1, torch.get_num_threads())
        key = (b1 - b0, threads)
        work = self._k_work.get(key)
        if work is None:
            work = self._k_work[key] = self.native.workspace(self._k_pad, self.n_in + 1, self.n_out, b1 - b0, threads)
        self.step_count += 1
        item = x.element_size()
        self.native.train_step(pad=self._k_pad, widths=self._k_widths, n_in1=self.n_in + 1, n_out=self.n_out,
                               activation=self.activation, flat=self.flat, m=self.m, v=self.v, lr=self._k_lr,
                               x=x.data_ptr() + b0 * item, y=yt.data_ptr() + b0 * item,
                               mask=None if mt is None else mt.data_ptr() + b0 * item, ld=ld, batch=b1 - b0,
                               betas=self.betas, eps=self.eps, step=self.step_count, loss=self._k_loss, work=work,
                               threads=threads)
        return self._k_loss

    def _adam(self) -> None:
        """torch.optim.Adam's update (no weight decay, no amsgrad) with a per-element lr."""
        b1, b2 = self.betas
        self.step_count += 1
        bc1, bc2 = 1 - b1 ** self.step_count, 1 - b2 ** self.step_count
        g = self.grad
        self.m.lerp_(g, 1 - b1)
        self.v.mul_(b2).addcmul_(g, g, value=1 - b2)
        denom = self.v.sqrt().div_(math.sqrt(bc2)).add_(self.eps)
        upd = torch.div(self.m, denom).mul_(self.lr_flat)
        self.flat.sub_(upd, alpha=1.0 / bc1)

    def fit_epoch(self, xa: torch.Tensor, y: torch.Tensor, order: torch.Tensor, batch_size: int,
                  epoch: int = 0, mask: torch.Tensor | None = None) -> torch.Tensor:
        """One pass over the samples in ``order``: xa (S, n_in + 1) with the ones column, y (S, n_out).
        Returns each model's mean minibatch MSE (weighted by batch size), (N,). The data are put in
        epoch order once (one gather), so every batch is a contiguous slice; a non-finite loss is
        detected at the end of the epoch (a NaN stays NaN) and raises naming the epoch and models."""
        total = torch.zeros(self.n_models, dtype=self.dtype, device=self.device)
        s = order.shape[0]
        yt = y.index_select(0, order).T.contiguous()       # (n_out, S)
        mt = None if mask is None else mask.index_select(0, order).T.contiguous()
        if self.native is not None:  # the kernel reads raw float32 memory
            xt = xa.T.index_select(1, order).to(self.dtype).contiguous()  # (n_in + 1, S), epoch order
            yt, mt = yt.to(self.dtype), None if mt is None else mt.to(self.dtype)
            for b0 in range(0, s, batch_size):
                b1 = min(b0 + batch_size, s)
                total.add_(self._native_step(xt, yt, mt, b0, b1, s), alpha=b1 - b0)
        else:
            xs = xa.index_select(0, order)                 # (S, n_in + 1), epoch order
            for b0 in range(0, s, batch_size):
                b1 = min(b0 + batch_size, s)
                total.add_(self.train_step(xs[b0:b1], yt[:, b0:b1], None if mt is None else mt[:, b0:b1]),
                           alpha=b1 - b0)
        if not bool(torch.isfinite(total).all()):
            bad = torch.nonzero(~torch.isfinite(total)).flatten().tolist()
            raise TrainingError(f"population: epoch {epoch}: non-finite training loss for model(s) {bad[:10]}")
        return total / s


KERNELS = ("auto", "native", "torch")
MAX_NATIVE_DEPTH = 8  # MAXDEPTH in population_kernel.c


def _resolve_kernel(kernel, dtype: torch.dtype, device: torch.device, depth: int = 1):
    """The compiled kernel for ``kernel='native'`` (raises when it cannot be had) or a
    :class:`~pipeline.training.native.PopulationKernel` given as such (a build for another target);
    for ``'auto'`` the kernel when float32 on the CPU, at most MAX_NATIVE_DEPTH hidden layers, it
    builds, and it measured faster than the torch path on this machine
    (:func:`pipeline.training.kernel_choice.auto_choice`), unless ``RIGTWIN_POPULATION_KERNEL=torch``;
    else None (the torch path)."""
    from pipeline.training import native

    if isinstance(kernel, native.PopulationKernel):
        lib, kernel = kernel, "native"
    elif kernel not in KERNELS:
        raise ConfigError(f"population: kernel: expected one of {list(KERNELS)}, got {kernel!r}")
    else:
        lib = None
    if kernel == "torch":
        return None
    fits = dtype == torch.float32 and device.type == "cpu" and depth <= MAX_NATIVE_DEPTH
    if kernel == "native":
        if depth > MAX_NATIVE_DEPTH:
            raise ConfigError(f"population: kernel 'native' takes up to {MAX_NATIVE_DEPTH} hidden layers, got {depth}")
        if not fits:
            raise ConfigError(f"population: kernel 'native' runs float32 on the CPU, got {dtype} on {device}")
        return lib or native.population_kernel()
    if not fits:
        return None
    from pipeline.training.kernel_choice import auto_choice

    return native.population_kernel() if auto_choice().name == "native" else None


def resolve_kernel_name(kernel: str, device: str | torch.device = "cpu", dtype: torch.dtype = torch.float32) -> str:
    """``'native'`` or ``'torch'``: what ``Population(kernel=kernel)`` would run (``'auto'`` decided
    here, by :func:`pipeline.training.kernel_choice.auto_choice`)."""
    return "torch" if _resolve_kernel(kernel, dtype, torch.device(device)) is None else "native"


def with_ones(x: torch.Tensor) -> torch.Tensor:
    """``[x, 1]`` (S, n_in + 1): the input layout of :meth:`Population.fit_epoch`."""
    return torch.cat([x, torch.ones(x.shape[0], 1, dtype=x.dtype, device=x.device)], dim=1).contiguous()


def fit_single(net: nn.Module, x: torch.Tensor, y: torch.Tensor, *, epochs: int, lr: float, batch_size: int = 256,
               seed: int = 0, betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-8,
               mask: torch.Tensor | None = None) -> list[float]:
    """The one-at-a-time reference: ``net`` trained with :class:`torch.optim.Adam` and the plain
    PyTorch loop on the data order of :func:`batch_orders` (seed ``seed``), exactly as a population
    with that seed sees it. Returns the mean minibatch MSE per epoch."""
    p0 = next(net.parameters())
    x, y = x.to(p0.device, p0.dtype), y.to(p0.device, p0.dtype)
    opt = torch.optim.Adam(net.parameters(), lr=lr, betas=betas, eps=eps)
    gen = batch_orders(seed)
    s_count = x.shape[0]
    history = []
    for epoch in range(1, epochs + 1):
        order = torch.randperm(s_count, generator=gen).to(p0.device)
        total = 0.0
        for b in range(math.ceil(s_count / batch_size)):
            idx = order[b * batch_size:(b + 1) * batch_size]
            err = net(x[idx]) - y[idx]
            if mask is not None:
                err = err * mask[idx]
            loss = (err ** 2).mean()
            if not torch.isfinite(loss):
                raise TrainingError(f"fit_single: epoch {epoch}, batch {b + 1}: non-finite loss")
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            total += float(loss.detach()) * idx.shape[0]
        history.append(total / s_count)
    return history


def fit_population(pop: Population, x: torch.Tensor, y: torch.Tensor, *, epochs: int, batch_size: int = 256,
                   seed: int = 0, mask: torch.Tensor | None = None) -> list[list[float]]:
    """Train every model of ``pop`` for ``epochs`` on x (S, n_in) -> y (S, n_out) with the data
    order of :func:`batch_orders` (seed ``seed``). Returns the per-epoch losses [epoch][model]."""
    if epochs < 1 or batch_size < 1:
        raise ConfigError(f"population: expected epochs >= 1 and batch_size >= 1, got {epochs}, {batch_size}")
    x, y = x.to(pop.device, pop.dtype), y.to(pop.device, pop.dtype)
    if x.shape[0] != y.shape[0] or x.shape[1:] != (pop.n_in,) or y.shape[1:] != (pop.n_out,):
        raise ConfigError(f"population: expected x (S, {pop.n_in}) and y (S, {pop.n_out}), got {tuple(x.shape)}, "
                          f"{tuple(y.shape)}")
    if not (torch.isfinite(x).all() and torch.isfinite(y).all()):
        raise TrainingError("population: the training data has a non-finite value; checked before epoch 1")
    xa = with_ones(x)
    gen = batch_orders(seed)
    hist = []
    for epoch in range(1, epochs + 1):
        order = torch.randperm(x.shape[0], generator=gen).to(pop.device)
        m = None if mask is None else mask.to(pop.device, pop.dtype)
        hist.append(pop.fit_epoch(xa, y, order, batch_size, epoch, m).tolist())
    return hist
