"""What ``shoal tune`` writes: the run store (resume), the candidates, the comparison, figures, report, replays.

``OUT/`` holds

* ``tune.json``: what was tuned (fingerprint, ranges, objectives, samples) and how it went;
* ``runs/part-*.parquet``: every evaluated run (candidate, scenario, draw, case, scheme, status and
  the team values of every metric); a rerun of the same command reads them back and resumes;
* ``candidates.parquet``: one row per candidate (generation, values, objective values, feasibility,
  Pareto membership, chosen);
* ``overlay.toml``: the chosen values, as ``shoal calibrate`` writes them (``include`` it in any scenario);
* ``comparison.csv``: the scenarios' own (thesis) values against the chosen ones on the tuning and the
  held-out set, per scheme and metric;
* ``figures/convergence.png`` and (several objectives) ``figures/pareto.png``, shown in ``report.md``
  and ``report.html``;
* ``heldout/*.toml`` and ``replay.txt``: every held-out draw as a scenario file ``shoal run`` runs,
  with the command lines for the scenario's own and for the chosen values.
"""

from __future__ import annotations

import base64
import json
import math
import shlex
import time
from collections.abc import Callable, Sequence
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from shoal.study.atomic import atomic_write_bytes, atomic_write_text
from shoal.study.calibrate import expand_values, overlay_toml
from shoal.study.names import safe_name
from shoal.study.tune import (
    COMPONENTS,
    TIME_METRICS,
    Sample,
    Score,
    TuneError,
    TuneProblem,
    candidate_key,
    infeasible_reason,
    score,
)
from shoal.study.tune_search import SearchResult

MANIFEST = "tune.json"
#: Metric components compared between the scenario's own and the chosen values.
COMPARED = ("position", "heading")


# --------------------------------------------------------------------------------------------------------------
# the run store: resume after an interruption
# --------------------------------------------------------------------------------------------------------------
def check_or_start(out_dir: Path, problem: TuneProblem, force: bool) -> int:
    """Start ``out_dir`` for ``problem`` or resume it: the number of stored runs read back into the cache.

    A directory holding another tune (other scenarios, ranges, objectives or
    draws) is refused unless ``force`` (then its tune files are removed).
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / MANIFEST
    fp = problem.fingerprint()
    if path.is_file():
        try:
            old = json.loads(path.read_text(encoding="utf-8")).get("fingerprint")
        except (ValueError, OSError):
            old = None
        if old != fp and not force:
            raise TuneError(
                f"--out {out_dir}: it holds another tune (other scenarios, --param ranges, --objective, --bound, "
                "--draws or --seed); give another --out, or --force to replace it"
            )
        if old != fp:
            for part in (out_dir / "runs").glob("part-*.parquet"):
                part.unlink()
    atomic_write_text(path, json.dumps(manifest(problem), indent=1, default=str) + "\n")
    return load_runs(out_dir, problem)


def manifest(problem: TuneProblem, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """The ``tune.json`` content."""
    return {
        "fingerprint": problem.fingerprint(),
        "scenarios": {n: s.origin for n, s in problem.sources.items()},
        "default_monte_carlo": list(problem.defaulted),
        "params": [{"key": p.key, "low": p.low, "high": p.high, "log": p.log} for p in problem.params],
        "baseline": problem.baseline,
        "objectives": [o.text for o in problem.objectives],
        "bounds": [b.text for b in problem.bounds],
        "samples": [{"scenario": s.scenario, "draw": s.draw, "split": s.split, "seed": s.seed} for s in problem.samples],
        **(extra or {}),
    }


def load_runs(out_dir: Path, problem: TuneProblem) -> int:
    """Read ``runs/part-*.parquet`` into the problem's cache; the number of rows read."""
    import pandas as pd

    parts = sorted((out_dir / "runs").glob("part-*.parquet"))
    n = 0
    for part in parts:
        try:
            frame = pd.read_parquet(part)
        except Exception:  # a damaged part (the machine stopped while writing): its runs are simulated again
            continue
        rows = [
            {k: v for k, v in r.items() if not (isinstance(v, float) and math.isnan(v) and "." in k)}
            for r in frame.to_dict("records")
        ]
        problem.cache.load(rows)
        n += len(rows)
    problem.cache.new.clear()
    return n


def flush_runs(out_dir: Path, problem: TuneProblem) -> None:
    """Write the runs simulated since the last flush as one new Parquet part (atomically)."""
    import pandas as pd

    rows = problem.cache.new
    if not rows:
        return
    folder = out_dir / "runs"
    folder.mkdir(parents=True, exist_ok=True)
    k = len(list(folder.glob("part-*.parquet")))
    path = folder / f"part-{k:05d}-{time.time_ns() % 10**9:09d}.parquet"
    frame = pd.DataFrame(rows)
    for c in ("message", "status", "case", "scheme", "scenario", "candidate"):
        if c in frame:
            frame[c] = frame[c].fillna("").astype(str)
    import io

    buf = io.BytesIO()
    frame.to_parquet(buf, index=False)
    atomic_write_bytes(path, buf.getvalue())
    problem.cache.new = []


# --------------------------------------------------------------------------------------------------------------
# candidates and the comparison
# --------------------------------------------------------------------------------------------------------------
def candidate_rows(problem: TuneProblem, result: SearchResult) -> list[dict[str, Any]]:
    """One row per candidate: generation, values, objective values (tuning set), feasibility, front, chosen."""
    front = set(result.front)
    chosen = candidate_key(result.chosen.values)
    rows = []
    for i, c in enumerate(result.candidates):
        row: dict[str, Any] = {"generation": c.generation, "index": c.index, **c.values}
        for o, v in zip(problem.objectives, c.score.values, strict=True):
            row[o.text] = v
        for sc, vals in c.score.per_scheme.items():  # each scheme's own aggregate and feasibility
            row |= {f"{o.text} [{sc}]": v for o, v in zip(problem.objectives, vals, strict=True)}
            row[f"feasible [{sc}]"] = c.score.scheme_score(sc).feasible
        row |= {
            "feasible": c.score.feasible,
            "infeasible_runs": c.score.infeasible_runs,
            "runs": c.score.runs,
            "reason": c.score.reason,
            "pareto": i in front,
            "chosen": candidate_key(c.values) == chosen and c is result.chosen,
        }
        rows.append(row)
    return rows


def _mean_ok(rows: Sequence[dict[str, Any]], column: str) -> float:
    vals = [float(r[column]) for r in rows if r.get("status") == "ok" and column in r and math.isfinite(float(r[column]))]
    return float(np.mean(vals)) if vals else math.nan


def comparison(problem: TuneProblem, chosen: dict[str, float]) -> list[dict[str, Any]]:
    """The scenarios' own values against ``chosen`` on both sets: per set, scheme and metric component.

    Each number is the mean over the set's samples of the runs that finished;
    ``ok`` counts them. The objective rows (``metric`` = the objective) are the
    tune's own aggregate.
    """
    out: list[dict[str, Any]] = []
    for split in ("tune", "held_out"):
        samples = problem.split(split)
        if not samples:
            continue
        base_rows, tuned_rows = problem.evaluate([problem.baseline, chosen], samples)
        sb = score(base_rows, problem.objectives, problem.bounds)
        st = score(tuned_rows, problem.objectives, problem.bounds)
        schemes = list(dict.fromkeys(str(r["scheme"]) for r in base_rows))
        metrics = [k[: -len(".x")] for k in _columns(base_rows + tuned_rows) if k.endswith(".x")]
        for sc in schemes:
            b = [r for r in base_rows if r["scheme"] == sc]
            t = [r for r in tuned_rows if r["scheme"] == sc]
            common = {"set": split, "scheme": sc}
            for k, o in enumerate(problem.objectives):
                out.append(_row(common, f"objective {o.text}", "", sb.per_scheme[sc][k], st.per_scheme[sc][k], b, t, problem))
            for m in metrics:
                for comp in COMPARED:
                    col = f"{m}.{'psi' if comp == 'heading' else comp}"
                    out.append(_row(common, m, comp, _mean_ok(b, col), _mean_ok(t, col), b, t, problem))
    return out


def _columns(rows: Sequence[dict[str, Any]]) -> list[str]:
    return list(dict.fromkeys(k for r in rows for k in r))


def _unit(metric: str, comp: str) -> str:
    if metric in TIME_METRICS:
        return "s"
    if metric == "saturation":
        return "share"
    if "effort" in metric:
        return "effort"
    return "rad" if comp == "heading" else "m"


def _row(
    common: dict[str, Any],
    metric: str,
    comp: str,
    base: float,
    tuned: float,
    b: Sequence[Any],
    t: Sequence[Any],
    problem: TuneProblem,
) -> dict[str, Any]:
    ok_b = sum(not infeasible_reason(r, problem.objectives, problem.bounds) for r in b)
    ok_t = sum(not infeasible_reason(r, problem.objectives, problem.bounds) for r in t)
    change = (tuned - base) / abs(base) if math.isfinite(base) and math.isfinite(tuned) and base != 0 else math.nan
    return {
        **common,
        "metric": metric,
        "component": comp,
        "unit": _unit(metric, comp) if comp else "",
        "scenario_values": base,
        "chosen": tuned,
        "change": change,
        "feasible_runs_scenario_values": f"{ok_b}/{len(b)}",
        "feasible_runs_chosen": f"{ok_t}/{len(t)}",
    }


# --------------------------------------------------------------------------------------------------------------
# replays of the held-out draws
# --------------------------------------------------------------------------------------------------------------
def draw_raw(problem: TuneProblem, sample: Sample) -> dict[str, Any]:
    """The scenario of one draw as ``shoal run`` runs it: drawn values and initial states set, no [monte_carlo]."""
    from shoal.scenarios.loader import load_raw
    from shoal.study.sweep import apply_values, perturbed_state

    src = problem.sources[sample.scenario]
    raw, _ = apply_values(src.raw, sample.values, src.origin)
    loaded = load_raw(raw, src.origin)
    mc = loaded.spec.monte_carlo
    assert mc is not None
    fleet = dict(raw.get("fleet") or {})
    if mc.initial_eta is not None or mc.initial_nu is not None:
        eta, nu = perturbed_state(loaded.spec, mc, sample.seed, src.origin)
        if mc.initial_eta is not None:
            fleet |= {"initial_eta": eta.tolist(), "initial_scale_eta": 1.0}
        if mc.initial_nu is not None:
            fleet |= {"initial_nu": nu.tolist(), "initial_scale_nu": 1.0}
    out = {k: v for k, v in raw.items() if k != "monte_carlo"}
    out["fleet"] = fleet
    info = dict(out.get("scenario") or {})
    info["description"] = f"{info.get('description', '')} [shoal tune: held-out draw {sample.draw}, seed {sample.seed}]".strip()
    out["scenario"] = info
    return out


def set_options(problem: TuneProblem, raw: dict[str, Any], values: dict[str, float]) -> list[str]:
    """``--set`` options of ``shoal run`` that give a draw file ``values`` (per-scheme keys by scheme index)."""
    ids = [str(e.get("id")) for e in raw.get("schemes") or [] if isinstance(e, dict)]
    out = []
    for key, v in values.items():
        parts = key.split(".")
        if parts[0] == "schemes":
            if parts[1] not in ids:
                continue
            key = f"schemes[{ids.index(parts[1])}]." + ".".join(parts[2:])
        out.append(f"--set {shlex.quote(f'{key}={v!r}')}")
    return out


def write_replays(out_dir: Path, problem: TuneProblem, chosen: dict[str, float]) -> list[str]:
    """``heldout/*.toml`` (one per held-out draw) and ``replay.txt``; the lines of ``replay.txt``."""
    import tomli_w

    folder = out_dir / "heldout"
    folder.mkdir(parents=True, exist_ok=True)
    lines = [
        "# Every held-out draw of this tune as a scenario file: run it with the scenario's own values,",
        "# then with the chosen ones (the --set options give it the values of overlay.toml).",
    ]
    for s in problem.split("held_out"):
        raw = draw_raw(problem, s)
        path = folder / f"{safe_name(Path(s.scenario).name.removesuffix('.toml'))}-draw-{s.draw:03d}.toml"
        atomic_write_text(path, tomli_w.dumps(_toml_ready(raw)))
        sets = " ".join(set_options(problem, raw, chosen))
        lines += [
            f"# {s.scenario}, held-out draw {s.draw} (seed {s.seed})",
            f"shoal run {shlex.quote(str(path))} --out {shlex.quote(str(out_dir / 'replay' / path.stem / 'scenario-values'))}",
            f"shoal run {shlex.quote(str(path))} {sets} --out {shlex.quote(str(out_dir / 'replay' / path.stem / 'chosen'))}",
        ]
    atomic_write_text(out_dir / "replay.txt", "\n".join(lines) + "\n")
    return lines


def _toml_ready(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _toml_ready(x) for k, x in v.items() if x is not None}
    if isinstance(v, (list, tuple)):
        return [_toml_ready(x) for x in v]
    if isinstance(v, np.generic):
        return v.item()
    return v


# --------------------------------------------------------------------------------------------------------------
# figures and the report
# --------------------------------------------------------------------------------------------------------------
def _figure(width: float = 6.4, height: float = 3.6) -> Any:
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), dpi=110, layout="constrained")


def _save(fig: Any, path: Path) -> Path:
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    atomic_write_bytes(path, buf.getvalue())
    return path


def convergence_figure(problem: TuneProblem, result: SearchResult, path: Path) -> Path:
    """Every feasible candidate, each generation's best and the best so far: per objective, or per scheme
    for a per-scheme search (each scheme's own objective)."""
    cands = [c for c in result.candidates if c.generation < result.generations]
    series: list[tuple[str, Callable[[Any], Score], int]] = []
    if result.per_scheme:
        schemes = list(dict.fromkeys(sc for c in cands for sc in c.score.per_scheme))
        series = [(f"{sc}: objective", partial(_scheme_score, sc), 0) for sc in schemes]
    else:
        series = [(o.text, _own_score, k) for k, o in enumerate(problem.objectives)]
    fig = _figure(6.4, 2.4 * len(series) + 0.6)
    axes = fig.subplots(len(series), 1, squeeze=False)[:, 0]
    gens = sorted({c.generation for c in cands})
    for ax, (label, get, k) in zip(axes, series, strict=True):
        feas = [(c.generation, get(c).values[k]) for c in cands if get(c).feasible and math.isfinite(get(c).values[k])]
        ax.scatter([g + 1 for g, _ in feas], [v for _, v in feas], s=10, color="0.6", label="feasible candidate")
        best_gen = [min((v for g2, v in feas if g2 == g), default=math.nan) for g in gens]
        so_far = np.fmin.accumulate(np.array(best_gen, dtype=float))
        ax.plot([g + 1 for g in gens], best_gen, "o-", color="C0", label="best of the generation")
        ax.plot([g + 1 for g in gens], so_far, "-", color="C3", label="best so far")
        ax.set_ylabel(label if len(label) < 40 else label[:37] + "...", fontsize=7)
        if feas and all(v > 0 for _, v in feas):
            ax.set_yscale("log")
        ax.grid(alpha=0.3)
    how = f"{result.method}{', one per scheme' if result.per_scheme else ''}, tuning set"
    title = f"Convergence ({how})" + (f"\n{problem.objectives[0].text}" if result.per_scheme else "")
    axes[0].set_title(title, fontsize=9)
    axes[0].legend(fontsize=7)
    axes[-1].set_xlabel("generation")
    return _save(fig, path)


def _own_score(c: Any) -> Score:
    return c.score


def _scheme_score(scheme: str, c: Any) -> Score:
    return c.score.scheme_score(scheme)


def pareto_figure(problem: TuneProblem, result: SearchResult, path: Path) -> Path:
    """The first two objectives of every feasible candidate, the front and the chosen point."""
    fig = _figure()
    ax = fig.subplots()
    feas = [c for c in result.candidates if c.score.feasible]
    ax.scatter([c.score.values[0] for c in feas], [c.score.values[1] for c in feas], s=10, color="0.6", label="feasible")
    front = sorted((result.candidates[i] for i in result.front), key=lambda c: c.score.values[0])
    ax.plot([c.score.values[0] for c in front], [c.score.values[1] for c in front], "o-", color="C0", label="Pareto front")
    ax.scatter([result.chosen.score.values[0]], [result.chosen.score.values[1]], s=80, color="C3", marker="*", label="chosen")
    for k, set_lim in ((0, ax.set_xlim), (1, ax.set_ylim)):  # zoom on the front: far outliers would flatten it
        f = [c.score.values[k] for c in front]
        hi = max(max(f), float(np.quantile([c.score.values[k] for c in feas], 0.5)))
        pad = 0.08 * (hi - min(f)) or 0.05 * abs(hi) or 1.0
        set_lim(min(f) - pad, hi + pad)
    ax.set_xlabel(problem.objectives[0].text, fontsize=8)
    ax.set_ylabel(problem.objectives[1].text, fontsize=8)
    ax.set_title("Pareto front (tuning set)", fontsize=10)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def _fmt(x: Any) -> str:
    if isinstance(x, float):
        if not math.isfinite(x):
            return "—"
        return f"{x:.4g}"
    return str(x)


def report_markdown(
    problem: TuneProblem, result: SearchResult, comp: Sequence[dict[str, Any]], figures: Sequence[Path], title: str
) -> str:
    """The report: what was tuned, the chosen values, the comparison on both sets, the figures."""
    n_tune, n_held = len(problem.split("tune")), len(problem.split("held_out"))
    lines = [
        f"# Tune: {title}",
        "",
        f"{result.method}: {result.generations} generations, {len(result.candidates)} candidates, "
        f"{problem.simulated} (candidate, draw) run sets simulated and {problem.from_cache} read back, "
        f"{result.wall_s:.1f} s. Tuning set: {n_tune} draws, held-out set: {n_held} draws "
        f"(scenarios: {', '.join(problem.sources)}"
        + (
            f"; {', '.join(problem.defaulted)} drew perturbed initial states, no [monte_carlo] section"
            if problem.defaulted
            else ""
        )
        + ").",
        "",
        "| parameter | range | scenario's value | chosen |",
        "| --- | --- | ---: | ---: |",
    ]
    for p in problem.params:
        lines.append(
            f"| `{p.key}` | [{p.low:g}, {p.high:g}]{' log' if p.log else ''} | {problem.baseline[p.key]:.4g} | "
            f"{result.chosen.values[p.key]:.4g} |"
        )
    if result.per_scheme:
        lines += [
            "",
            "Every key is per scheme: one optimiser per scheme, in lockstep (one batch per generation); "
            "each scheme's best feasible values are combined (the last candidate).",
        ]
    if result.unsolved:
        lines += [
            "",
            f"**No feasible candidate for {', '.join(result.unsolved)}**: the scenario's own values are kept "
            "for its keys; narrow or move the ranges.",
        ]
    lines += ["", "Objectives: " + "; ".join(f"`{o.text}`" for o in problem.objectives)]
    if problem.bounds:
        lines += ["", "Bounds: " + "; ".join(f"`{b.text}`" for b in problem.bounds)]
    lines += [
        "",
        "## The scenario's values against the chosen ones",
        "",
        "Mean over the draws of each set (runs that finished); `change` is relative to the scenario's values.",
        "",
        "| set | scheme | metric | component | scenario's values | chosen | change | feasible runs |",
        "| --- | --- | --- | --- | ---: | ---: | ---: | --- |",
    ]
    for r in comp:
        ch = "—" if not math.isfinite(r["change"]) else f"{r['change']:+.1%}"
        lines.append(
            f"| {r['set']} | {r['scheme']} | {r['metric']} | {r['component']} {r['unit']} | {_fmt(r['scenario_values'])} | "
            f"{_fmt(r['chosen'])} | {ch} | {r['feasible_runs_scenario_values']} → {r['feasible_runs_chosen']} |"
        )
    lines += ["", "## Figures", ""] + [f"![{f.stem}](figures/{f.name})" for f in figures]
    lines += ["", "Replay any held-out draw with `shoal run`: see `replay.txt`."]
    return "\n".join(lines) + "\n"


def report_html(markdown: str, out_dir: Path) -> str:
    """A self-contained HTML page of the markdown report (tables and embedded figures; no scripts)."""
    import html

    body: list[str] = []
    table: list[str] = []

    def flush() -> None:
        if table:
            rows = [r.strip("|").split("|") for r in table if not set(r.replace("|", "").strip()) <= set("-: ")]
            head, rest = rows[0], rows[1:]
            body.append("<table><tr>" + "".join(f"<th>{html.escape(c.strip())}</th>" for c in head) + "</tr>")
            body.extend("<tr>" + "".join(f"<td>{html.escape(c.strip())}</td>" for c in r) + "</tr>" for r in rest)
            body.append("</table>")
            table.clear()

    for line in markdown.splitlines():
        if line.startswith("|"):
            table.append(line)
            continue
        flush()
        if line.startswith("!["):
            name = line[line.index("(") + 1 : -1]
            data = base64.b64encode((out_dir / name).read_bytes()).decode()
            body.append(f'<p><img alt="{html.escape(name)}" src="data:image/png;base64,{data}"></p>')
        elif line.startswith("## "):
            body.append(f"<h2>{html.escape(line[3:])}</h2>")
        elif line.startswith("# "):
            body.append(f"<h1>{html.escape(line[2:])}</h1>")
        elif line.strip():
            body.append(f"<p>{html.escape(line)}</p>")
    flush()
    style = (
        "body{font-family:sans-serif;max-width:70em;margin:auto}table{border-collapse:collapse}"
        "td,th{border:1px solid #ccc;padding:2px 6px}"
    )
    head = f"<!doctype html><html><head><meta charset='utf-8'><title>shoal tune</title><style>{style}</style></head>"
    return f"{head}<body>{''.join(body)}</body></html>\n"


def write_outputs(out_dir: Path, problem: TuneProblem, result: SearchResult, title: str, wall_s: float) -> dict[str, Any]:
    """Every output file of a finished search; returns the comparison rows and file names."""
    import io

    import pandas as pd

    flush_runs(out_dir, problem)
    values = expand_values(result.chosen.values, [s.raw for s in problem.sources.values()])
    atomic_write_text(out_dir / "overlay.toml", overlay_toml(values, f"shoal tune {title}"))
    buf = io.BytesIO()
    pd.DataFrame(candidate_rows(problem, result)).to_parquet(buf, index=False)
    atomic_write_bytes(out_dir / "candidates.parquet", buf.getvalue())
    comp = comparison(problem, result.chosen.values)
    flush_runs(out_dir, problem)
    cols = list(comp[0]) if comp else []
    frame = pd.DataFrame(comp, columns=cols)
    atomic_write_text(out_dir / "comparison.csv", frame.to_csv(index=False))
    figs = [convergence_figure(problem, result, out_dir / "figures" / "convergence.png")]
    if len(problem.objectives) > 1 and result.front:
        figs.append(pareto_figure(problem, result, out_dir / "figures" / "pareto.png"))
    write_replays(out_dir, problem, result.chosen.values)
    md = report_markdown(problem, result, comp, figs, title)
    atomic_write_text(out_dir / "report.md", md)
    atomic_write_text(out_dir / "report.html", report_html(md, out_dir))
    extra = {
        "method": result.method,
        "generations": result.generations,
        "candidates": len(result.candidates),
        "chosen": result.chosen.values,
        "chosen_objectives": list(result.chosen.score.values),
        "per_scheme": result.per_scheme,
        "unsolved": result.unsolved,
        "population_eval_s": result.eval_s,
        "wall_s": wall_s,
    }
    atomic_write_text(out_dir / MANIFEST, json.dumps(manifest(problem, extra), indent=1, default=str) + "\n")
    return {"comparison": comp, "figures": [f.name for f in figs]}


__all__ = ["COMPONENTS", "check_or_start", "flush_runs", "write_outputs"]
