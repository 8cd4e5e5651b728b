"""The sections of ``reports/index.html``, one function per section, each from :class:`Sources`.

Order and ids: ``data``, ``reconstruction``, ``tuning``, ``training``, ``validation``,
``control``, ``deploy``, ``inputs``. Each part of a section depends on one input; an absent input
leaves a "not run: PATH is missing" note in its place (see :class:`~pipeline.reports.markup.Section`).
"""

from __future__ import annotations

import numpy as np
import polars as pl

from pipeline.reports import figures
from pipeline.reports.markup import Section, esc, figure, fmt, fmt_mse, paragraph, table
from pipeline.reports.sources import AXES, PATHS, STATES, Missing, Sources
from pipeline.reports.summaries import (
    SEED_SOURCE,
    SEED_TABLE2,
    decimate,
    durations,
    gray_black_ratio,
    longest_run,
)

__all__ = [
    "SECTION_IDS",
    "STATE_WINDOW_S",
    "all_sections",
    "control_section",
    "data_section",
    "deploy_section",
    "inputs_section",
    "model_label",
    "reconstruction_section",
    "training_section",
    "tuning_section",
    "validation_section",
]

SECTION_IDS = ("data", "reconstruction", "tuning", "training", "validation", "control", "deploy", "inputs")
#: Units of the reconstructed states (as the reconstruct stage writes them; MU: machine units).
STATE_UNITS = {"omega_m": "MU", "psi": "rad", "dpsi": "rad/s", "omega_t": "MU", "dphi": "rad/s", "phi": "rad"}
#: Seconds of the shown run in the state plot (a longer span makes the bands unreadable).
STATE_WINDOW_S = 60.0
#: Most points per line in the trace plot.
TRACE_POINTS = 4000
_MODEL_ORDER = ("black_box", "gray_box", "gray_box_datasheet", "truth")
_CONTROL_METRICS = ("mse_psi", "mse_phi", "ve_um", "ve_ut", "step_ms")


def model_label(model: str) -> str:
    return {"black_box": "black-box", "gray_box": "gray-box", "gray_box_datasheet": "gray-box, datasheet",
            "truth": "truth model"}.get(model, model)


def ordered_models(models) -> list[str]:
    models = list(models)
    return [m for m in _MODEL_ORDER if m in models] + [m for m in models if m not in _MODEL_ORDER]


def _h3(text: str) -> str:
    return f"<h3>{esc(text)}</h3>"


# ----------------------------------------------------------------------------- data


def data_section(src: Sources) -> Section:
    sec = Section("data", "Data", "The logs behind the twin: experiments and their durations, the region of "
                  "the operating space they cover, the splits, and the ingest quality per log.")
    states = src.states()
    if isinstance(states, Missing):
        sec.parts.append(states)
    else:
        d = durations(states)
        rows = [(r["source"], r["experiment"], r["logs"], r["runs"], r["samples"], float(r["seconds"]),
                 f"{fmt(r['psi_min'])} … {fmt(r['psi_max'])}", f"{fmt(r['phi_min'])} … {fmt(r['phi_max'])}")
                for r in d.iter_rows(named=True)]
        total = float(d["seconds"].sum())
        skipped = (paragraph(f"Skipped {len(src.skipped_states)} tables without the CE 150 signals: "
                             + ", ".join(src.skipped_states)) if src.skipped_states else "")
        sec.parts.append(_h3("Experiments") + table(
            ["source", "experiment", "logs", "runs", "samples", "duration [s]", "psi range [rad]", "phi range [rad]"],
            rows, caption=f"Reconstructed-state tables ({PATHS['states']}): {total:.1f} s in all") + skipped)
        sources = sorted(states["source"].unique().to_list())
        groups = {s: (states["source"] == s).to_numpy() for s in sources} if len(sources) > 1 else None
        png = figures.coverage_histogram(states["phi"].to_numpy(), states["psi"].to_numpy(), groups)
        sec.parts.append(_h3("Coverage of the operating region") + figure(
            png, "2-D histogram of psi against phi",
            "Samples per cell of measured elevation psi against azimuth phi (log colour scale), all rows and per source."))
    manifest = src.manifest()
    if isinstance(manifest, Missing):
        sec.parts.append(manifest)
    else:
        rows = [(source, split, v["rows"], float(v["seconds"]), ", ".join(v.get("experiments") or []),
                 len(v.get("logs") or []))
                for source, splits in manifest.items() for split, v in splits.items()]
        sec.parts.append(_h3("Splits") + table(["source", "split", "rows", "seconds", "experiments", "logs"], rows,
                                               caption=PATHS["manifest"]))
    ingest = src.ingest()
    if isinstance(ingest, Missing):
        sec.parts.append(ingest)
    else:
        rows = [(log, v.get("source", "–"), v.get("experiment", "–"), v["samples"], v["gaps"], v["interpolated"],
                 v["dropped"]) for log, v in sorted(ingest.items())]
        sec.parts.append(_h3("Ingest") + table(
            ["log", "source", "experiment", "samples", "gaps", "interpolated", "dropped"], rows, caption=PATHS["ingest"]))
    logs = src.logs()
    if isinstance(logs, Missing):
        sec.parts.append(logs)
    else:
        rows = []
        for name, info in sorted(logs.items()):
            start, end = info.get("start_ns"), info.get("end_ns")
            seconds = (end - start) / 1e9 if start is not None and end is not None else None
            rows.append((name, info["messages"], seconds, len(info.get("problems") or [])))
        sec.parts.append(_h3("Raw logs") + table(["log", "messages", "duration [s]", "problems"], rows,
                                                 caption=PATHS["logs"]))
    return sec


# ----------------------------------------------------------------------------- reconstruction


def reconstruction_section(src: Sources) -> Section:
    sec = Section("reconstruction", "State reconstruction",
                  "Full state trajectories by EKF (filter) and RTS smoothing; accuracy against the known truth "
                  "of generated data, and one run's smoothed states with their +-2 standard-deviation band.")
    rec = src.reconstruct()
    if isinstance(rec, Missing):
        sec.parts.append(rec)
    else:
        names = [s for s in STATES if s in rec.rmse_filter or s in rec.rmse_smoother]
        names += [s for s in {**rec.rmse_filter, **rec.rmse_smoother} if s not in names]
        rows = []
        for s in names:
            f, sm = rec.rmse_filter.get(s), rec.rmse_smoother.get(s)
            rows.append((s, STATE_UNITS.get(s, ""), f, sm, sm / f if f and sm is not None else None))
        text = table(["state", "unit", "RMSE filter", "RMSE smoother", "smoother / filter"], rows,
                     caption=f"Generated data with known truth ({PATHS['reconstruct']})")
        notes = []
        if rec.nis_mean is not None:
            notes.append(f"mean NIS {fmt(rec.nis_mean)} (expected {fmt(rec.nis_expected)})")
        if rec.samples_per_s is not None:
            notes.append(f"throughput {fmt(rec.samples_per_s)} samples/s (filter + smoother)")
        if "nis_rig_mean" in rec.extra:
            notes.append(f"mean NIS on rig data {fmt(rec.extra['nis_rig_mean'])}")
        sec.parts.append(_h3("Filter vs smoother") + text + (paragraph("; ".join(notes) + ".") if notes else ""))
    states = src.states()
    if isinstance(states, Missing):
        sec.parts.append(states)
    else:
        prefer = {"source": "generated"} | ({"experiment": "interactions"} if "experiment" in states.columns else {})
        pick = longest_run(states, ["log", "segment", "run"], prefer=prefer)  # both axes moving
        run = src.state_run(pick["log"])
        if "segment" in run.columns:
            run = run.filter(pl.col("segment") == pick["segment"])
        run = run.filter(pl.col("run") == pick["run"]).sort("t")
        t = run["t"].to_numpy()
        run = run.filter(pl.col("t") <= t[0] + STATE_WINDOW_S)
        t = run["t"].to_numpy() - t[0]
        has_truth = all(f"true_{s}" in run.columns for s in STATES)
        png = figures.state_bands(
            t,
            {s: run[f"x_{s}"].to_numpy() for s in STATES},
            {s: run[f"std_{s}"].to_numpy() for s in STATES},
            STATE_UNITS,
            truth={s: run[f"true_{s}"].to_numpy() for s in STATES} if has_truth else None,
            measured={a: run[a].to_numpy() for a in AXES},
            title=f"log {pick['log']}, run {pick['run']}")
        what = "with the truth (dashed)" if has_truth else "(no truth: rig data)"
        sec.parts.append(_h3("Reconstructed states") + figure(
            png, "reconstructed states with uncertainty bands",
            f"Smoothed states of log {pick['log']} run {pick['run']}, first {STATE_WINDOW_S:.0f} s, +-2 std band, "
            f"{what}; grey dots: measured angles."))
    return sec


# ----------------------------------------------------------------------------- tuning


def tuning_section(src: Sources) -> Section:
    sec = Section("tuning", "Architecture search",
                  "Networks trained by the search, their size against their prediction error, and the best one.")
    tun = src.tuning()
    if isinstance(tun, Missing):
        sec.parts.append(tun)
    else:
        rows = [("networks", tun.networks), ("seconds", tun.seconds)]
        rows += [("kernel", tun.kernel)] if tun.kernel else []
        rows += [(f"best {k}", v if not isinstance(v, (dict, list)) else fmt(v)) for k, v in tun.best.items()]
        sec.parts.append(_h3("Search") + table(["", "value"], [(k, v) for k, v in rows], caption=PATHS["tuning"]))
    res = src.tuning_results()
    if isinstance(res, Missing):
        sec.parts.append(res)
    else:
        res = res.with_columns(width=pl.col("hidden").list.max().fill_null(0))
        best = int(np.argmin(res["score"].to_numpy()))
        if not isinstance(tun, Missing):
            match = np.flatnonzero(res["weights"].to_numpy() == tun.best["weights"])
            if len(match):
                best = int(match[np.argmin(np.abs(res["score"].to_numpy()[match] - tun.best["score"]))])
        png = figures.tuning_plots(res["weights"].to_numpy(), res["score"].to_numpy(), res["error"].to_numpy(),
                                   res["layers"].to_numpy(), res["width"].to_numpy(), best=best)
        top = res.with_row_index("i").sort("score").head(10)
        cols = [c for c in ("config_id", "layers", "hidden", "activation", "epochs", "dataset", "weights", "error",
                            "score") if c in top.columns]
        rows = [tuple(r[c] for c in cols) for r in top.iter_rows(named=True)]
        sec.parts.append(_h3("Pareto plot") + figure(
            png, "architecture search: score and error against size",
            f"{res.height} networks ({PATHS['tuning_results']}); the star marks the best network, the black line "
            "the Pareto front (the least error for a given number of weights).")
            + table(cols, rows, caption="Ten best networks by score"))
    return sec


# ----------------------------------------------------------------------------- training


def training_section(src: Sources) -> Section:
    sec = Section("training", "Training", "Pretraining on generated data, then fine-tuning on rig data, "
                  "with early stopping on each validation split.")
    tr = src.train()
    if isinstance(tr, Missing):
        sec.parts.append(tr)
    else:
        rows = [("family", tr.family), ("structure", tr.structure), ("trainable parameters", tr.trainable),
                ("epochs pretrain", tr.epochs_pretrain),
                ("epochs finetune", tr.epochs_finetune), ("stopped early", tr.stopped_early),
                ("final validation loss", tr.val_loss), ("seconds", tr.seconds)]
        for phase, d in tr.phases.items():
            rows += [(f"{phase} {k.replace('_', ' ')}", v) for k, v in sorted(d.items())]
        sec.parts.append(_h3("Summary") + table(["", "value"], rows, caption=PATHS["train"]))
    curves = src.curves()
    if isinstance(curves, Missing):
        sec.parts.append(curves)
    else:
        png = figures.training_curves({p: {n: (c.steps, c.values) for n, c in d.items()} for p, d in curves.items()})
        sec.parts.append(_h3("Training curves") + figure(
            png, "training and validation loss per epoch", f"dvclive curves ({PATHS['curves']})"))
    return sec


# ----------------------------------------------------------------------------- validation


def table2_rows(mse: dict[str, dict[str, float]]) -> list[tuple]:
    """Rows of the Table-2 comparison: model, ours psi, ours phi, seed psi, seed phi."""
    return [(model_label(m), fmt_mse(mse[m]["psi"]), fmt_mse(mse[m]["phi"]),
             fmt_mse(SEED_TABLE2.get(m, {}).get("psi")), fmt_mse(SEED_TABLE2.get(m, {}).get("phi")))
            for m in ordered_models(mse)]


def validation_section(src: Sources) -> Section:
    sec = Section("validation", "Validation", "n-step-ahead prediction of the measured angles on the test split, "
                  "as in the seed paper's Table 2 and Figure 15.")
    val = src.validation()
    if isinstance(val, Missing):
        sec.parts.append(val)
    else:
        head = ["model", "MSE psi (ours)", "MSE phi (ours)", "MSE psi (seed)", "MSE phi (seed)"]
        rows = table2_rows(val.mse)
        start = {"filter": "every prediction starts from the causal EKF estimate of the identified gray box",
                 "smoother": "every prediction starts from the RTS-smoothed reconstruction (it has seen the future)"
                 }.get(val.start or "", "")
        if val.mse_smoother_start:
            head += ["MSE psi (smoother start)", "MSE phi (smoother start)"]
            rows = [(*r, fmt_mse(val.mse_smoother_start.get(m, {}).get("psi")),
                     fmt_mse(val.mse_smoother_start.get(m, {}).get("phi")))
                    for r, m in zip(rows, ordered_models(val.mse))]
        t2 = table(head, rows, caption=f"{val.n_step}-step-ahead MSE [{val.units}] on {val.samples} "
                   f"test samples{f' ({val.family})' if val.family else ''}; a locked axis's windows excluded"
                   f"{'; ' + start if start else ''}; seed: {SEED_SOURCE}", cls="table2")
        ratios = [(a, gray_black_ratio(val.mse, a), gray_black_ratio(SEED_TABLE2, a)) for a in AXES]
        t3 = table(["axis", "gray / black (ours)", "gray / black (seed)"],
                   [(a, fmt(o, 3), fmt(s, 3)) for a, o, s in ratios],
                   caption="How much better the black-box model predicts than the gray-box model")
        sec.parts.append(_h3("Table 2") + t2 + t3)
        if val.free_run:
            sec.parts.append(table(["model", "free-run MSE psi", "free-run MSE phi"],
                                   [(model_label(m), fmt_mse(val.free_run[m]["psi"]), fmt_mse(val.free_run[m]["phi"]))
                                    for m in ordered_models(val.free_run)],
                                   caption=f"Free-run simulation error [{val.units}]: each model from the same start "
                                           "state to the end of each test piece on the measured inputs"))
    ident = src.identify()
    if isinstance(ident, Missing):
        sec.parts.append(ident)
    else:
        rows = [(name, fmt(v["datasheet"], 4), f"{fmt(v['value'], 4)} ± {fmt(v['std'], 2)}",
                 fmt(v["value"] / v["datasheet"], 3) if v["datasheet"] else "–",
                 "at a bound" if name in ident["at_bound"] else "")
                for name, v in ident["parameters"].items()]
        fit = ident["fit_val"]
        t4 = table(["parameter", "datasheet", "identified ± s.e.", "identified / datasheet", ""], rows,
                   caption="The gray box: CE 150 nominal-model parameters fitted to the rig's train split (multi-step "
                           f"output error over {ident['horizon']} samples, start chosen on val; s.e. from the "
                           "Jacobian, a lower bound)")
        t5 = table(["gray box", "output error psi", "output error phi"],
                   [(label, fmt_mse(fit[m]["psi"]), fmt_mse(fit[m]["phi"]))
                    for label, m in (("datasheet", "datasheet"), ("identified", "identified"))],
                   caption=f"Output error on the rig's val split [rad^2], MSE over horizons 1 … {ident['horizon']}")
        sec.parts.append(_h3("Gray box: identified parameters") + t4 + t5)
    sec.parts.append(study_part(src))
    traces = src.traces()
    if isinstance(traces, Missing):
        sec.parts.append(traces)
    else:
        pick = longest_run(traces, ["run"])
        run = traces.filter(pl.col("run") == pick["run"]).sort("t")
        run = run[decimate(run.height, TRACE_POINTS)]
        models = [m for m in ("black_box", "gray_box", "gray_box_datasheet", "truth")
                  if all(f"{a}_{m}" in run.columns for a in AXES)]
        n_step = val.n_step if not isinstance(val, Missing) else None
        png = figures.prediction_traces(
            run["t"].to_numpy(), {a: run[a].to_numpy() for a in AXES},
            {m: {a: run[f"{a}_{m}"].to_numpy() for a in AXES} for m in models},
            n_step if n_step is not None else "n", title=f"run {pick['run']}")
        sec.parts.append(_h3("Predicted vs measured (Figure 15)") + figure(
            png, "predicted and measured psi and phi over time",
            f"Run {pick['run']} of {PATHS['traces']}: each prediction is made from the state n steps earlier."))
    if not isinstance(val, Missing):
        series = [(model_label(m), m, val.mse_by_horizon[m]) for m in ordered_models(val.mse_by_horizon)]
        if series:
            png = figures.error_vs_horizon(series, AXES)
            sec.parts.append(_h3("Error vs horizon") + figure(
                png, "MSE against prediction horizon", f"MSE [{val.units}] of the h-step-ahead prediction, h = 1 … n"))
    return sec


def _spread_cell(s: dict[str, float] | None) -> str:
    return "–" if s is None else f"{fmt(s['mean'], 3)} [{fmt(s['min'], 3)}, {fmt(s['max'], 3)}]"


def study_stale(root, study: dict) -> str | None:
    """Why ``study.json`` no longer describes this project (params, study file, tuned choice or
    the code it ran have changed since ``make study``), or None when it still does."""
    from pipeline.validation.study import fingerprint

    try:
        texts = [(root / rel).read_text(encoding="utf-8") if (root / rel).is_file() else ""
                 for rel in ("params.yaml", study.get("study_file") or "studies/ce150.yaml", "models/tuned.json")]
    except OSError as exc:
        return f"cannot check: {exc}"
    if study.get("fingerprint") and fingerprint(*texts) == study["fingerprint"]:
        return None
    return "params.yaml, the study file, models/tuned.json or the pipeline's code changed since; rerun make study"


def study_part(src: Sources) -> str | Missing:
    """The validation study (``make study``): the ratios' spread over truths and seeds."""
    st = src.study()
    if isinstance(st, Missing):
        return st
    seed = st["seed_ratios"]
    rows = [(name, t["description"], _spread_cell(t["ratio_psi"]), _spread_cell(t["ratio_phi"]),
             _spread_cell(t["ratio_datasheet_psi"]), _spread_cell(t["ratio_datasheet_phi"]),
             "yes" if t["reaches"] else "no") for name, t in st["truths"].items()]
    head = ["truth", "perturbation", "gray / black psi", "gray / black phi", "datasheet gray / black psi",
            "datasheet gray / black phi", f"worst seed >= seed paper ({fmt(seed['psi'], 3)}x, {fmt(seed['phi'], 3)}x)"]
    minutes = f", {st['seconds'] / 60:.0f} min" if st["seconds"] is not None else ""
    t1 = table(head, rows, caption=f"10-step MSE ratio gray box / black box (above 1: the black box predicts "
                                   f"better), mean [min, max] over {st['seeds']} training seeds, on each truth's own "
                                   f"{st['split'] or 'test'} split, {st['start'] or '?'} start, gray box identified on "
                                   f"that truth's data. make study, profile {st['profile']}, git {st['git_rev']}, "
                                   f"{st['cpu']}{minutes}")
    exps = sorted({e for t in st["truths"].values() for e in t["by_experiment"]})
    t2 = table(["truth", *[f"{e} {a}" for e in exps for a in AXES]],
               [(name, *[_spread_cell(t["by_experiment"].get(e, {}).get(a)) for e in exps for a in AXES])
                for name, t in st["truths"].items()],
               caption="The same ratio per experiment (– : the axis is locked in that experiment)")
    stale = study_stale(src.root, st)
    warn = paragraph(f"Stale: {stale}.") if stale else ""
    return _h3("Spread over truths and seeds") + warn + t1 + t2


# ----------------------------------------------------------------------------- later stages


def control_section(src: Sources) -> Section:
    sec = Section("control", "Control", "The controllers designed from the model (seed 000 section 4), and their "
                  "closed-loop tracking in simulation, on the rig and deployed.")
    des = src.design()
    if isinstance(des, Missing):
        sec.parts.append(des)
    else:
        rows = [(c, model_label(m), d["status"], fmt(d["max_abs_pole"], 5), d["points"], fmt(d["max_residual"], 2),
                 d["reason"] or "") for c, by in des.items() for m, d in by.items()]
        sec.parts.append(_h3("Design") + table(
            ["controller", "designed from", "status", "max |pole| (full linearised loop)", "operating points",
             "max steady-state residual", "why refused"], rows,
            caption=f"{PATHS['design']}: a design with a closed-loop pole on or outside the unit circle at any "
                    "operating point is refused and never shipped (docs/control.md)"))
    ctrl = src.control()
    if isinstance(ctrl, Missing):
        sec.parts.append(ctrl)
    else:
        keys = [k for k in _CONTROL_METRICS if any(k in m for e in ctrl.values() for m in e.values())]
        keys += sorted({k for e in ctrl.values() for m in e.values() for k in m} - set(keys))
        rows = [(c, env, *(m.get(k) for k in keys)) for c, envs in ctrl.items() for env, m in envs.items()]
        sec.parts.append(table(["controller", "environment", *keys], rows, caption=PATHS["control"]))
    traces = src.control_traces()
    if not isinstance(traces, Missing) and traces.height:
        runs = {}
        for (ctrl_name, env), g in traces.group_by(["controller", "env"], maintain_order=True):
            g = g.sort("t")[decimate(g.height, TRACE_POINTS)]
            runs[f"{ctrl_name} ({env})"] = {c: g[c].to_numpy() for c in g.columns if c not in ("controller", "env")}
        sec.parts.append(_h3("Closed loop (Figures 17, 19, 21)") + figure(
            figures.closed_loop(runs), "references, angles and inputs of each closed-loop run",
            f"{PATHS['control_traces']}: each accepted design in simulation (the identified gray box as the plant) "
            "and on the virtual rig (host in the loop)"))
    return sec


def deploy_section(src: Sources) -> Section:
    sec = Section("deploy", "Deployment", "The verified bundle on the target: its hash, the C code's accuracy "
                  "against the reference, step times and memory.")
    dep = src.deploy()
    if isinstance(dep, Missing):
        sec.parts.append(dep)
    else:
        sec.parts.append(table(["", "value"], list(dep.items()), caption=PATHS["deploy"]))
    return sec


def inputs_section(src: Sources) -> Section:
    """The files read so far (call last): path, bytes, SHA-256."""
    sec = Section("inputs", "Inputs", "Every file this report was made from.")
    if src.read:
        rows = [(f.path, f.size, f.sha256[:16]) for f in sorted(set(src.read), key=lambda f: f.path)]
        sec.parts.append(table(["file", "bytes", "sha256 (first 16)"], rows))
    else:
        sec.parts.append(Missing("every input"))
    return sec


def all_sections(src: Sources) -> list[Section]:
    """Every section, in page order (``SECTION_IDS``)."""
    secs = [data_section(src), reconstruction_section(src), tuning_section(src), training_section(src),
            validation_section(src), control_section(src), deploy_section(src)]
    return secs + [inputs_section(src)]
