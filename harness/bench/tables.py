"""The bench's tables (text) and its throughput plot."""

from __future__ import annotations

from pathlib import Path

from harness.bench.measure import (
    CONTRACT,
    FORMULATION_NAMES,
    MITSUBA_FULL,
    MITSUBA_PRELIMINARY,
    ORACLE,
    PRECISION_NAMES,
    SHADING_ENTRANTS,
    STREAMING,
)


def _si(x: float) -> str:
    for scale, suffix in ((1e12, "T"), (1e9, "G"), (1e6, "M"), (1e3, "k")):
        if x >= scale:
            return f"{x / scale:.3g}{suffix}"
    return f"{x:.3g}"


def format_tables(record: dict) -> str:
    counts = record["config"]["spheres"]
    rows: dict[str, dict[int, dict]] = {}
    for r in record["results"]:
        rows.setdefault(r["entry"], {})[r["spheres"]] = r
    width = max(len(name) for name in rows) + 2 if rows else 10
    header = "".ljust(width) + "".join(f"{m} sphere{'s' if m != 1 else ''}".rjust(14) for m in counts)
    lines = []
    for title, key in (("rays/s", "rays_per_s"), ("ray-sphere tests/s", "tests_per_s")):
        lines += ["", f"{title} (* = on a prefix of the rays, see 'rays' in the JSON)", header]
        for name, cells in rows.items():
            line = name.ljust(width)
            for m in counts:
                cell = cells.get(m)
                line += ("-" if cell is None else _si(cell[key]) + ("*" if cell["subsampled"] else " ")).rjust(14)
            lines.append(line)
    hits = {m: r["hit_fraction"] for r in record["results"] if r["entry"] == "drjit rtg-f32"
            for m in [r["spheres"]]}
    if hits:
        lines += ["", "hit fraction (drjit rtg-f32): " + ", ".join(f"{m}: {h:.2f}" for m, h in hits.items())]
    lines += ["", "ratios of rays/s, measured in this run"]
    for r in record["ratios"]:
        lines.append(f"  {r['spheres']:4d} spheres  {r['numerator']} / {r['denominator']}: {r['ratio']:.3g}")
    lines += ["", "targets (issue 6)"]
    for t in record["targets"]:
        if t["met"] is None:
            lines.append(f"  {t['entry']} >= {t['wanted']:g} x {t['against']} at {t['spheres']} spheres: not measured")
            continue
        verdict = "MET" if t["met"] else "MISSED"
        lines.append(f"  {verdict:6s} {t['entry']} >= {t['wanted']:g} x {t['against']} at {t['spheres']} "
                     f"sphere{'s' if t['spheres'] != 1 else ''}: {t['ratio']:.3g} x")
        if t["note"]:
            lines.append(f"         {t['note']}")
    if record["breakdown"]:
        lines += ["", "Dr.Jit call breakdown (ms): total = Python tracing + kernel + other; kernel ns/test, GB/s"]
        for b in record["breakdown"]:
            lines.append(f"  {b['entry']:18s} {b['spheres']:4d} spheres  {b['total_s'] * 1e3:8.2f} = "
                         f"{b['trace_s'] * 1e3:6.2f} + {b['kernel_s'] * 1e3:8.2f} + {b['other_s'] * 1e3:6.2f}   "
                         f"{b['kernel_ns_per_test']:.3f} ns/test, {b['kernel_GB_per_s'] or 0:.1f} GB/s "
                         f"(streaming {b['streaming_GB_per_s'] or 0:.1f} GB/s)")
    if record.get("stages"):
        lines += ["", "Dr.Jit kernel parts (ms, kernel time only; each part includes the ones before it)",
                  "  " + "".ljust(22) + "".join(k.rjust(14) for k in ("read", "+terms", "+discriminant",
                                                                   "+roots", "full"))]
        for st in record["stages"]:
            lines.append(f"  {st['entry']:18s} {st['spheres']:4d}" + "".join(
                f"{st[k] * 1e3:14.2f}" for k in ("read_s", "terms_s", "discriminant_s", "roots_s", "full_s")))
    if record.get("shading"):
        numpy_name, drjit_name = SHADING_ENTRANTS
        lines += ["", f"shading: whole custom render, samples/s ({numpy_name}: numpy shader, {drjit_name}: "
                      "Dr.Jit shader), ratio Dr.Jit / numpy measured in this run"]
        for row in record["shading"]:
            rates = row["samples_per_s"]
            lines.append(f"  {row['scene']:24s} {row['samples']:9d} samples  {_si(rates[numpy_name]):>7s} "
                         f"{_si(rates[drjit_name]):>7s}  {row['ratio']:.3g} x   ({', '.join(row['stages'])})")
    for s in record["skipped"]:
        lines.append(f"skipped: {s}")
    return "\n".join(lines)


def _style(name: str) -> dict:
    """One colour per formulation and precision, one marker and line per backend."""
    colours = {f"{f}-{p}": f"C{i}" for i, (f, p) in enumerate(
        (f, p) for f in FORMULATION_NAMES for p in PRECISION_NAMES)}
    colours.update({MITSUBA_PRELIMINARY: "C6", MITSUBA_FULL: "C7", ORACLE: "C8", STREAMING: "black"})
    key = name.split(" ")[1] if name.startswith(("drjit ", "numpy ")) else name
    style = {"color": colours.get(key, "C9"), "marker": "o", "linestyle": "-"}
    if name == STREAMING:
        style.update(marker="", linestyle="--", linewidth=2)
    elif name == CONTRACT:
        style.update(marker="D", linestyle="-.")
    elif name.startswith("numpy"):
        style.update(marker="x", linestyle=":")
    elif name.startswith("mitsuba"):
        style.update(marker="s")
    elif name == ORACLE:
        style.update(marker="^")
    return style


def plot(record: dict, path: Path) -> None:
    from harness.report.figures import plt

    rows: dict[str, list[tuple[int, float, float]]] = {}
    for r in record["results"]:
        rows.setdefault(r["entry"], []).append((r["spheres"], r["rays_per_s"], r["tests_per_s"]))
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8), dpi=100)
    for name, points in rows.items():
        points.sort()
        for ax, k in zip(axes, (1, 2)):
            ax.plot([p[0] for p in points], [p[k] for p in points], label=name, **_style(name))
    for ax, label in zip(axes, ("rays/s", "ray-sphere tests/s")):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("spheres")
        ax.set_ylabel(label)
        ax.grid(True, which="major", alpha=0.3)
    cfg = record["config"]
    axes[0].set_title(f"throughput, {cfg['rays']} rays, median of {cfg['repeats']}", fontsize=10)
    axes[1].legend(fontsize=7, loc="center left", bbox_to_anchor=(1.02, 0.5))
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)


# --- harness bench --scale ---------------------------------------------------------------------------------

SCALE_COLUMNS = ("scene", "pixels", "spheres", "reference s (min/median)", "run s (min/median)", "ratio (median)",
                 "custom s", "ratio w/o custom", "run peak MiB", "reference peak MiB", "load avg")
"""The columns of the scale table; ``load avg``: the median of the 1-minute load averages taken before each
timed command of the rung."""


def _pair(summary: dict) -> str:
    if summary["median_s"] is None:
        return "failed"
    return f"{summary['min_s']:.2f} / {summary['median_s']:.2f}"


def _cells(rows: list[list[str]]) -> list[str]:
    """Aligned columns (the first left, the others right); a short row's last cell (a note such as "refused
    by limit X") runs on unaligned and does not widen its column."""
    n = len(rows[0])
    widths = [max(len(row[k]) for row in rows if len(row) == n) for k in range(n)]
    out = []
    for row in rows:
        cells = [cell.ljust(w) if k == 0 else cell.rjust(w) for k, (cell, w) in enumerate(zip(row, widths))]
        if len(row) < n:
            cells[-1] = row[-1]
        out.append("  ".join(cells + row[n:]).rstrip())
    return out


def format_scale(record: dict) -> str:
    """The table of ``harness bench --scale`` (:mod:`harness.bench.scale`): one line a rung, then the
    compile times and the crossover; every number from ``record``."""
    cfg = record["config"]
    rows = [list(SCALE_COLUMNS)]
    refusals, failures = [], []
    for r in record["rungs"]:
        head = [r["name"], str(r["pixels"]), str(r["spheres"])]
        if r["refused"]:
            refusals.append(f"  {r['name']}: refused by limit {r['refused']['limit']} ({r['refused']['message']})")
            rows.append(head + [f"refused by limit {r['refused']['limit']}"])
            continue
        s = r["summary"]
        ratio = "-" if s["ratio_median"] is None else f"{s['ratio_median']:.2f}"
        custom, own = s["run"].get("custom_median_s"), s["run"].get("own_ratio_median")
        rows.append(head + [_pair(s["reference"]), _pair(s["run"]), ratio,
                            "-" if custom is None else f"{custom:.2f}", "-" if own is None else f"{own:.2f}",
                            f"{s['run']['peak_mib']:.0f}",
                            f"{s['reference']['peak_mib']:.0f}", f"{s['load_avg_median']:.2f}"])
        for command in ("reference", "run"):
            for sample in r[command]:
                if not sample["ok"]:
                    failures.append(f"  {r['name']}: {command} exit {sample['exit_code']}: {sample['last_line']}")
    lines = [f"wall time of `harness reference` and `harness run --no-stiff` (child processes), min / median of "
             f"{cfg['repeats']}, ratio = median run / median reference; custom s: the median run's custom render "
             "(its `custom` stage; where forked workers judge the tiles, its share of their wall time), ratio w/o "
             "custom = (median run - that) / median reference: the harness's own cost; peak memory of the child "
             "(its process tree's summed PSS, sampled every 0.1 s); "
             "1-minute load average before each command (median)", *_cells(rows)]
    if refusals:
        lines += ["", "refused by the scene validator (harness/scene_limits.py):", *refusals]
    if failures:
        lines += ["", "commands that did not finish as expected:", *failures]
    lines += ["", f"Dr.Jit kernel compile time by sphere count: first call of {cfg['compile_intersector']} in a "
                  f"fresh process with an empty kernel cache, {cfg['compile_rays']} rays, min / median of "
                  f"{cfg['repeats']}"]
    rows = [["spheres", "first call s", "second call s", "LLVM compile s", "load avg"]]
    for c in record["compile"]:
        if c.get("skipped"):
            rows.append([str(c["spheres"]), f"not measured: {c['skipped']}"])
            continue
        if c["refused"]:
            rows.append([str(c["spheres"]), f"refused by limit {c['refused']['limit']}"])
            continue
        rows.append([str(c["spheres"])] + [f"{c[k]['min']:.3f} / {c[k]['median']:.3f}" for k in
                                           ("first_call_s", "second_call_s", "llvm_compile_s")]
                    + [f"{c['load_avg_median']:.2f}"])
        if c["disk_cache_hit"]:
            rows[-1].append("(found in the disk cache: not a cold compile)")
    lines += ["  " + line for line in _cells(rows)] if len(rows) > 1 else ["  (no sphere counts in this ladder)"]
    cross = record["crossover"]
    if cross is not None:
        lines += ["", f"crossover: rays/s of {cross['custom']} (brute force) over {cross['mitsuba']} (BVH), "
                      f"{cross['rays']} rays, median of interleaved rounds"]
        if cross["skipped"]:
            lines.append(f"  not measured: {cross['skipped']}")
        rows = [["spheres", "custom rays/s", "Mitsuba rays/s", "custom / Mitsuba", "load avg"]]
        for row in cross["rows"]:
            e = row["entries"]
            rows.append([str(row["spheres"]), _si(e[cross["custom"]]["rays_per_s"]),
                         _si(e[cross["mitsuba"]]["rays_per_s"]), f"{row['custom_over_mitsuba']:.3g}",
                         f"{row['load_avg'][0]:.2f}"])
        if cross["rows"]:
            lines += ["  " + line for line in _cells(rows)]
        bracket = cross["bracket"]
        if cross["crossing_spheres"] is not None:
            lines.append(f"  Mitsuba's BVH is faster from about {cross['crossing_spheres']:.0f} spheres "
                         f"(custom faster at {bracket[0]}, Mitsuba at {bracket[1]}; interpolated log-log)")
        elif bracket is not None:
            lines.append(f"  Mitsuba's BVH is faster already at {bracket[1]} spheres")
        elif cross["rows"]:
            tail = (f"; counts from {cross['refused_from']['spheres']} refused by limit "
                    f"{cross['refused_from']['limit']}") if cross["refused_from"] else ""
            lines.append(f"  no crossover: custom faster up to {cross['rows'][-1]['spheres']} spheres{tail}")
    return "\n".join(lines)
