"""The error-against-run-time page of ``harness sweep``: log-log plots with the
Pareto front marked, per scene and for the suite, and the table behind them."""

from __future__ import annotations

from pathlib import Path

from harness import results as results_layer
from harness.report.figures import plt
from harness.report.html import copy_static, environment
from harness.results import SweepPoint


def _error(p: SweepPoint, floor: float) -> float:
    return max(p.wrong_fraction + (p.t_rel_err_p99 if p.metric == "hits" else 0.0), floor)


def plot_points(path: Path, points: list[SweepPoint], title: str) -> None:
    fig, ax = plt.subplots(figsize=(6.5, 4.2), dpi=100)
    floor = 1e-17  # exact answers sit on the axis floor of a log scale
    pixels = bool(points) and points[0].metric == "pixels"
    for p in points:
        error = _error(p, floor)
        ax.scatter(p.seconds, error, s=60 if p.pareto else 25, marker="o" if p.pareto else "x",
                   edgecolors="black" if p.pareto else None, zorder=3)
        ax.annotate(p.entrant, (p.seconds, error), fontsize=7, xytext=(4, 3), textcoords="offset points")
    front = sorted((p.seconds, _error(p, floor)) for p in points if p.pareto)
    if len(front) > 1:
        ax.step([f[0] for f in front], [f[1] for f in front], where="post", color="grey", lw=1, zorder=2,
                label="Pareto front")
        ax.legend(fontsize=8)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("run time (s, median)")
    ax.set_ylabel("pixel RMSE (reference noise removed)" if pixels else "wrong-ray share + p99 relative t error")
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="major", alpha=0.3)
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)


def write_sweep_report(run_dir: Path, points: list[SweepPoint], suite: list[SweepPoint], *, command: str,
                       repeats: int) -> Path:
    scenes = list(dict.fromkeys(p.scene for p in points))
    plots = {}
    for name in scenes:
        plots[name] = f"sweep_{name}.png"
        plot_points(run_dir / plots[name], [p for p in points if p.scene == name and p.metric == "hits"], name)
        pixel_points = [p for p in points if p.scene == name and p.metric == "pixels"]
        if pixel_points:
            plots[f"{name} (pixels)"] = f"sweep_{name}_pixels.png"
            plot_points(run_dir / plots[f"{name} (pixels)"], pixel_points,
                        f"{name}: Monte Carlo, error against spp cost")
    plot_points(run_dir / "sweep_suite.png", suite, "suite: total time, worst error")
    summary = results_layer.sweep_summary(points, suite, command=command, repeats=repeats)
    results_layer.write_results(run_dir, summary)
    copy_static(run_dir)
    page = environment().get_template("sweep.html.j2").render(
        run=summary, scenes=list(plots), plots=plots, points=summary["sweep"]["points"],
        suite=summary["sweep"]["suite"], root="")
    path = run_dir / "sweep.html"
    path.write_text(page)
    return path
