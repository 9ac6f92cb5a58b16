"""Every scheme of the thesis under acoustic communication: runs the comm/* scenarios and tabulates them.

    python tools/comm_study.py --out runs/comm            # run the four scenarios (compiled engine; ~1 min)
    python tools/comm_study.py --from runs/comm --doc docs/communication.md --figures docs/communication

``--from DIR`` reads DIR/<study> (delay, delay-leader-onboard, loss, tdma) written by ``shoal run comm/NAME --out DIR/NAME``.
The tables are the team values of ``metrics.csv``: the position (x, y) RMS over agents of each metric,
in metres; the control effort is max |u| (m/s^2), the acceleration-level command.
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
from pathlib import Path

import pandas as pd

STUDIES = {
    "delay": ("comm/delay", "fixed delay on every link"),
    "delay-leader-onboard": (
        "comm/delay-leader-onboard",
        "fixed delay between vehicles, the leader's trajectory known on board (no delay from the leader)",
    ),
    "loss": ("comm/loss", "Bernoulli packet loss (packets every 0.25 s, 0.1 s delay, extrapolating hold)"),
    "tdma": ("comm/tdma", "six-vehicle TDMA channel (500 bit/s, 256-bit packets, 1.2 s slots, 8.4 s cycle, 10 % loss)"),
}
METRICS = (
    ("steady_state_error", "steady-state error (m)"),
    ("max_error", "max error (m)"),
    ("max_abs_control_effort", "max abs u (m/s^2)"),
)


def team_position(metrics: pd.DataFrame, runs: pd.DataFrame) -> pd.DataFrame:
    """One row per (case, scheme): the position RMS of each team metric, NaN for a diverged run."""
    team = metrics[(metrics["agent"] == "team") & metrics["dof"].isin(["x", "y"])]
    rows = []
    for (case, scheme), g in team.groupby(["case", "scheme"], sort=False):
        row: dict[str, object] = {"case": case, "scheme": scheme}
        for m, _ in METRICS:
            v = g[g["metric"] == m]["value"].to_numpy(dtype=float)
            row[m] = math.sqrt(float((v * v).mean())) if v.size else math.nan
        rows.append(row)
    out = pd.DataFrame(rows)
    status = runs.set_index(["case", "scheme"])["status"]
    missing = [(c, s) for (c, s), st in status.items() if st != "ok"]
    for case, scheme in missing:
        out = pd.concat([out, pd.DataFrame([{"case": case, "scheme": scheme, **{m: math.nan for m, _ in METRICS}}])])
    out["status"] = [status.get((c, s), "ok") for c, s in zip(out["case"], out["scheme"], strict=True)]
    return out


def markdown(df: pd.DataFrame, labels: dict[str, str], metric: str) -> str:
    """A cases x schemes table of one metric (``diverged`` where the run diverged)."""
    cases = list(dict.fromkeys(df["case"]))
    schemes = list(dict.fromkeys(df["scheme"]))
    head = "| case | " + " | ".join(labels.get(s, s) for s in schemes) + " |"
    lines = [head, "| --- |" + " ---: |" * len(schemes)]
    for c in cases:
        cells = []
        for s in schemes:
            r = df[(df["case"] == c) & (df["scheme"] == s)]
            if r.empty or r["status"].iloc[0] != "ok":
                cells.append("diverged")
            else:
                v = float(r[metric].iloc[0])
                cells.append("—" if math.isnan(v) else f"{v:.3g}")
        lines.append(f"| {c} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def figure(df: pd.DataFrame, labels: dict[str, str], title: str, path: Path) -> None:
    """Steady-state and maximum position error per scheme against the case (log scale)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    cases = list(dict.fromkeys(df["case"]))
    fig = Figure(figsize=(9, 3.4))
    FigureCanvasAgg(fig)
    for k, (metric, ylabel) in enumerate(METRICS[:2]):
        ax = fig.add_subplot(1, 2, k + 1)
        for s in dict.fromkeys(df["scheme"]):
            ys = []
            for c in cases:
                r = df[(df["case"] == c) & (df["scheme"] == s)]
                ys.append(float(r[metric].iloc[0]) if not r.empty and r["status"].iloc[0] == "ok" else math.nan)
            ax.plot(range(len(cases)), ys, marker="o", label=labels.get(s, s))
        ax.set_xticks(range(len(cases)), cases)
        ax.set_yscale("log")
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
    fig.axes[0].legend(fontsize=7, frameon=False)
    fig.suptitle(title, fontsize=10)
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.14, top=0.88, wspace=0.3)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main() -> int:
    """Run or read the studies; print or write the tables."""
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, help="run the scenarios into OUT/<study>")
    ap.add_argument("--from", dest="source", type=Path, help="read OUT/<study> written earlier")
    ap.add_argument("--doc", type=Path, help="write the tables into this Markdown file (between the study markers)")
    ap.add_argument("--figures", type=Path, help="write one PNG per study into this folder")
    args = ap.parse_args()
    root = args.out or args.source
    if root is None:
        ap.error("give --out DIR (run) or --from DIR (read)")
    if args.out is not None:
        for study, (name, _) in STUDIES.items():
            cmd = ["shoal", "run", name, "--out", str(root / study), "--no-figures", "--no-report", "--quiet", "--force"]
            subprocess.run(cmd, check=False)
    parts = []
    for study, (name, what) in STUDIES.items():
        d = root / study
        if not (d / "metrics.csv").is_file():
            print(f"{d}: no metrics.csv, skipped", file=sys.stderr)
            continue
        metrics = pd.read_csv(d / "metrics.csv", keep_default_na=False, na_values=[""])
        runs = pd.read_csv(d / "runs.csv", keep_default_na=False, na_values=[""])
        labels = dict(zip(runs["scheme"], runs["label"], strict=False))
        df = team_position(metrics, runs)
        block = [f"### `{name}`: {what}", ""]
        for metric, title in METRICS:
            block += [f"Team {title}, position RMS over agents:", "", markdown(df, labels, metric), ""]
        if args.figures is not None:
            png = args.figures / f"{study}.png"
            figure(df, labels, f"{name}: {what}", png)
            rel = png.relative_to(args.doc.parent) if args.doc is not None else png
            block += [f"![{name}]({rel.as_posix()})", ""]
        parts.append("\n".join(block))
    text = "\n".join(parts)
    if args.doc is None:
        print(text)
        return 0
    doc = args.doc.read_text(encoding="utf-8")
    start, end = "<!-- comm-study:start -->", "<!-- comm-study:end -->"
    if start in doc and end in doc:
        doc = doc[: doc.index(start) + len(start)] + "\n" + text + "\n" + doc[doc.index(end) :]
    else:
        doc += f"\n{start}\n{text}\n{end}\n"
    args.doc.write_text(doc, encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
