"""The paper's experiments as one command each (``scl evaluate --experiment NAME``).

Every experiment is a list of rows; a row is one ``scl evaluate`` (planner, scene ranges,
ablation) run into ``OUT/<row>/`` (resumable, :mod:`scl.evaluation.records`), on the same base
seed and stream, so every row sees the same scenes where its ranges agree. Rows of the same
settings in several experiments share their folder (``scl`` at 8–10 objects and 3 levels is a
row of all four), and the planners of one command share each scene's rendering and perception
(``front_cache`` of :func:`scl.run.evaluate_episode`). After the rows, ``OUT/<name>.json`` and
``OUT/<name>.md`` hold the table — success with its 95 % Wilson interval, completion with its
95 % normal interval clipped to [0, 1], steps, errors — beside the paper's numbers, and
``OUT/<name>.png`` plots success and completion (against objects or levels for those two
experiments).

- ``table1``: the planners at 8–10 objects, 3 levels (the paper's Table 1, plus ``geometric``
  and ``oracle``);
- ``ablations``: ``scl`` with one stage replaced by its oracle (segmentation, poses, graph) and
  without the executor's "place first" layer, beside ``scl`` and ``oracle``;
- ``objects``: ``scl`` on 8–10, 10–14, 15–19, 20–24 objects, 3 levels (the paper's
  :math:`10 \\le N < 15` etc., Table 2);
- ``levels``: ``scl`` on 1 … 5 levels, 8–10 objects (Table 3; the shipped models were trained
  on 3 levels).

As in the paper, steps and errors are means over the successful episodes (``n/a`` when none
succeeded); success and completion are over all of them.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from scl.core.outputs import write_text_atomic
from scl.core.stats import mean_interval, wilson_interval

__all__ = ["EXPERIMENTS", "ExperimentRow", "experiment_table", "run_experiment"]


@dataclass(frozen=True)
class ExperimentRow:
    """One row: what ``scl evaluate`` runs, and the paper's figures for it (``None``: the paper
    has none)."""

    name: str
    label: str
    planner: str
    objects: tuple[int, int] = (8, 10)
    levels: tuple[int, int] = (3, 3)
    oracle: str = "none"
    place_first: bool = True
    paper: dict[str, float] | None = None
    x: float | None = None
    """Where the row sits on the plot's axis (objects or levels)."""


def _paper(success: float, completion: float, steps: float | None = None) -> dict[str, float]:
    out = {"success": success, "completion": completion}
    if steps is not None:
        out["steps"] = steps
    return out


EXPERIMENTS: dict[str, tuple[ExperimentRow, ...]] = {
    "table1": (
        ExperimentRow("scl", "SCL (learned graph)", "scl", paper=_paper(95.1, 98.7, 1.0)),
        ExperimentRow("mlp", "MLP", "mlp", paper=_paper(76.2, 81.7, 1.0)),
        ExperimentRow(
            "classical-random",
            "Classical random",
            "classical-random",
            paper=_paper(90.1, 98.0, 1.48),
        ),
        ExperimentRow(
            "classical-iterative",
            "Classical iterative",
            "classical-iterative",
            paper=_paper(45.8, 81.8, 1.56),
        ),
        ExperimentRow("geometric", "Geometric graph (no learning)", "geometric"),
        ExperimentRow("oracle", "Oracle (true graph and poses)", "oracle"),
    ),
    "ablations": (
        ExperimentRow("scl", "SCL", "scl"),
        ExperimentRow(
            "oracle-segmentation", "SCL, true segmentation", "scl", oracle="segmentation"
        ),
        ExperimentRow("oracle-poses", "SCL, true classes and poses", "scl", oracle="poses"),
        ExperimentRow("oracle-graph", "SCL, true graph", "scl", oracle="graph"),
        ExperimentRow("no-place-first", "SCL, no place-first layer", "scl", place_first=False),
        ExperimentRow("oracle", "Oracle (everything true)", "oracle"),
    ),
    "objects": (
        ExperimentRow("scl", "8 ≤ N ≤ 10", "scl", (8, 10), paper=_paper(95.1, 98.7), x=9),
        ExperimentRow(
            "objects-10-14", "10 ≤ N < 15", "scl", (10, 14), paper=_paper(93.9, 98.2), x=12
        ),
        ExperimentRow(
            "objects-15-19", "15 ≤ N < 20", "scl", (15, 19), paper=_paper(81.1, 97.9), x=17
        ),
        ExperimentRow(
            "objects-20-24", "20 ≤ N < 25", "scl", (20, 24), paper=_paper(73.7, 96.7), x=22
        ),
    ),
    "levels": tuple(
        ExperimentRow(
            "scl" if k == 3 else f"levels-{k}",
            f"{k} level{'s' if k > 1 else ''}",
            "scl",
            (8, 10),
            (k, k),
            x=k,
            paper=_paper(*p),
        )
        for k, p in zip(
            range(1, 6),
            ((100.0, 100.0), (100.0, 100.0), (94.5, 98.6), (88.0, 98.4), (79.8, 97.0)),
            strict=True,
        )
    ),
}


@dataclass
class RowFigures:
    """The figures of one finished row."""

    row: ExperimentRow
    episodes: int
    successes: int
    completion: list[float] = field(default_factory=list)
    steps_success: list[float] = field(default_factory=list)
    planning_steps_success: list[float] = field(default_factory=list)
    position_error_success: list[float] = field(default_factory=list)
    orientation_error_sym_success: list[float] = field(default_factory=list)
    failures: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        lo, hi = wilson_interval(self.successes, self.episodes)
        c_lo, c_hi = mean_interval(self.completion)
        if math.isnan(c_lo):  # fewer than two episodes: no interval (JSON has no NaN)
            c_lo = c_hi = None
        else:  # a share: the normal interval clipped to [0, 1]
            c_lo, c_hi = max(0.0, c_lo), min(1.0, c_hi)
        if math.isnan(lo):
            lo = hi = None
        return {
            "row": self.row.name,
            "label": self.row.label,
            "planner": self.row.planner,
            "objects": list(self.row.objects),
            "levels": list(self.row.levels),
            "oracle": self.row.oracle,
            "place_first": self.row.place_first,
            "episodes": self.episodes,
            "successes": self.successes,
            "success_rate": self.successes / max(1, self.episodes),
            "success_wilson95": [lo, hi],
            "completion_rate": _mean(self.completion),
            "completion_normal95": [c_lo, c_hi],
            "steps_per_object_success": _mean_std(self.steps_success),
            "planning_steps_per_object_success": _mean_std(self.planning_steps_success),
            "position_error_success_m": _mean_std(self.position_error_success),
            "orientation_error_sym_success": _mean_std(self.orientation_error_sym_success),
            "failures": self.failures,
            "paper": self.row.paper,
        }


def _mean(values: Sequence[float]) -> float | None:
    return float(np.mean(values)) if len(values) else None


def _mean_std(values: Sequence[float]) -> dict[str, float | None]:
    if not len(values):
        return {"mean": None, "std": None}
    return {"mean": float(np.mean(values)), "std": float(np.std(values))}


def row_figures(row: ExperimentRow, episodes: Sequence[dict]) -> RowFigures:
    """The figures of ``row`` from its episode records (``OUT/<row>/episodes.jsonl`` rows)."""
    fig = RowFigures(row, len(episodes), sum(bool(e["success"]) for e in episodes))
    for e in episodes:
        fig.completion.append(float(e["completion"]))
        if e.get("failure"):
            kind = str(e["failure"]).split(":")[0][:60]
            fig.failures[kind] = fig.failures.get(kind, 0) + 1
        if not e["success"]:
            continue
        n = max(1, int(e["objects"]))
        fig.steps_success.append(float(e["steps_per_object"]))
        fig.planning_steps_success.append(float(e.get("planning_steps", e["planned"])) / n)
        fig.position_error_success.extend(float(v) for v in e["position_error"])
        fig.orientation_error_sym_success.extend(float(v) for v in e["orientation_error_sym"])
    return fig


def _pct(value: float | None) -> str:
    return "n/a" if value is None or math.isnan(value) else f"{100 * value:.1f}"


def _ms(stat: dict[str, float | None], spec: str, scale: float = 1.0) -> str:
    if stat["mean"] is None:
        return "n/a"
    return f"{format(scale * stat['mean'], spec)} ± {format(scale * stat['std'], spec)}"


def experiment_table(name: str, figures: Sequence[dict[str, Any]]) -> str:
    """The Markdown table of an experiment's rows (:meth:`RowFigures.to_dict`)."""
    lines = [
        "| row | episodes | success % (95 % Wilson) | completion % (95 % CI) | steps / object "
        "| planning steps / object | position error (mm) | sym. orientation error "
        "| paper: success / completion / steps |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for f in figures:
        lo, hi = f["success_wilson95"]
        c_lo, c_hi = f["completion_normal95"]
        paper = f["paper"]
        paper_text = (
            "—"
            if paper is None
            else f"{paper['success']:.1f} / {paper['completion']:.1f}"
            + (f" / {paper['steps']:.2f}" if "steps" in paper else "")
        )
        lines.append(
            f"| {f['label']} (`{f['row']}`) | {f['episodes']} | {f['successes']}/{f['episodes']} = "
            f"{_pct(f['success_rate'])} ({_pct(lo)}–{_pct(hi)}) | "
            f"{_pct(f['completion_rate'])} ({_pct(c_lo)}–{_pct(c_hi)}) | "
            f"{_ms(f['steps_per_object_success'], '.2f')} | "
            f"{_ms(f['planning_steps_per_object_success'], '.2f')} | "
            f"{_ms(f['position_error_success_m'], '.2f', 1000.0)} | "
            f"{_ms(f['orientation_error_sym_success'], '.4f')} | {paper_text} |"
        )
    return "\n".join(lines) + "\n"


def plot_experiment(name: str, figures: Sequence[dict[str, Any]], path: Path) -> Path:
    """Success and completion of the rows (ours with 95 % intervals, the paper's beside):
    against the x of the rows for ``objects`` and ``levels``, as bars otherwise."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), constrained_layout=True)
    rows = list(figures)
    xs = [EXPERIMENT_ROWS[name][f["row"]].x for f in rows]
    along = all(x is not None for x in xs)
    positions = np.array(xs if along else range(len(rows)), dtype=float)
    for ax, key, title in (
        (axes[0], "success", "success (%)"),
        (axes[1], "completion", "completion (%)"),
    ):
        ours = np.array([100 * (f[f"{key}_rate"] or 0.0) for f in rows])
        band = np.array(
            [
                [
                    np.nan if v is None else v
                    for v in f[f"{key}_wilson95" if key == "success" else "completion_normal95"]
                ]
                for f in rows
            ],
            dtype=float,
        )
        err = np.abs(100 * band.T - ours)
        err = np.nan_to_num(err)
        paper = [f["paper"][key] if f["paper"] else np.nan for f in rows]
        if along:
            ax.errorbar(
                positions, ours, yerr=err, marker="o", capsize=3, label="scl (this project)"
            )
            ax.plot(positions, paper, "s--", color="grey", label="paper")
            ax.set_xlabel("objects" if name == "objects" else "levels")
            ax.set_xticks(positions)
        else:
            ax.bar(positions - 0.2, ours, 0.4, yerr=err, capsize=3, label="this project")
            ax.bar(positions + 0.2, paper, 0.4, color="lightgrey", label="paper")
            ax.set_xticks(positions)
            ax.set_xticklabels([f["row"] for f in rows], rotation=30, ha="right", fontsize=8)
        ax.set_ylim(0, 105)
        ax.set_title(title)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower left")
    n = max((f["episodes"] for f in rows), default=0)
    fig.suptitle(f"{name}: {n} episodes per row", fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


EXPERIMENT_ROWS = {name: {r.name: r for r in rows} for name, rows in EXPERIMENTS.items()}


def run_experiment(
    name: str,
    out: str | Path,
    evaluate: Callable[..., dict[str, Any]],
    settings: dict[str, Any],
    progress: bool = True,
    front_cache: dict | None = None,
) -> dict[str, Any]:
    """Run every row of experiment ``name`` into ``out/<row>/`` with ``evaluate``
    (:func:`scl.run.evaluate_planner`, given ``settings``: num_scenes, seed, split, sensors,
    ...; ``front_cache`` shared by its rows), then write the table, the JSON and the plot;
    returns the JSON."""
    if name not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {name!r} (available: {', '.join(EXPERIMENTS)})")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    figures = []
    for row in EXPERIMENTS[name]:
        summary = evaluate(
            row.planner,
            objects=row.objects,
            levels=row.levels,
            oracle=row.oracle,
            place_first=row.place_first,
            out=out / row.name,
            progress=progress,
            front_cache=front_cache,
            **settings,
        )
        episodes = [
            json.loads(line)
            for line in (out / row.name / "episodes.jsonl").read_text().splitlines()
            if line.strip()
        ]
        wanted = {e["index"] for e in summary["episodes"]}
        episodes = sorted((e for e in episodes if e["index"] in wanted), key=lambda e: e["index"])
        figures.append(row_figures(row, episodes).to_dict())
    result = {
        "format": "scl.experiment/1",
        "experiment": name,
        "settings": {k: v for k, v in settings.items() if k != "weights"}
        | {"weights": str(settings.get("weights")) if settings.get("weights") else None},
        "rows": figures,
    }
    write_text_atomic(out / f"{name}.json", json.dumps(result, indent=1, allow_nan=False))
    head = (
        f"# Experiment `{name}`\n\n{settings['num_scenes']} episodes per row, base seed "
        f"{settings['seed']}, `{settings['split']}` stream. Steps and errors over the "
        "successful episodes, as in the paper.\n\n"
    )
    write_text_atomic(out / f"{name}.md", head + experiment_table(name, figures))
    plot_experiment(name, figures, out / f"{name}.png")
    return result
