"""Matplotlib figures of the report. Each function returns a Figure; context.py saves it as PNG and PDF.

Every figure takes already computed estimates (harness/report/stats.py), so what is drawn is exactly
what the tables print.
"""

from __future__ import annotations

import itertools
import math
import re
import textwrap
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from harness.report.stats import Estimate  # noqa: E402

# One colour per algorithm in every figure; other labels take the next free colour.
ALGORITHM_COLORS = {
    "madpo": "#d62728",
    "happo": "#1f77b4",
    "hatrpo": "#2ca02c",
    "mappo": "#9467bd",
    "a2po": "#ff7f0e",
}
_EXTRA_COLORS = ["#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf", "#393b79", "#637939", "#843c39"]


FAILED_MARK = "failed-run-end"  # the gid of the x markers at the end of runs that failed part-way


def colors_for(labels: list[str]) -> dict[str, str]:
    """Algorithm names keep their colour everywhere; other labels (study values) take distinct ones, then
    tab20's, then the same again (a report may compare any number of arms)."""
    tab20 = [matplotlib.colors.to_hex(c) for c in matplotlib.colormaps["tab20"].colors]
    taken = set(ALGORITHM_COLORS.values())
    palette = list(dict.fromkeys(c for c in _EXTRA_COLORS + tab20 if c not in taken))
    out, extra = {}, itertools.cycle(palette)
    for label in labels:
        out[label] = ALGORITHM_COLORS.get(label.lower()) or next(extra)
    return out


@dataclass
class CurvePanel:
    """One subplot: a line with a band per label, against env steps."""

    title: str
    steps: np.ndarray
    lines: dict[str, Estimate]
    note: str = ""  # e.g. how many runs reach the end
    runs: dict[str, np.ndarray] = field(default_factory=dict)  # label -> runs reaching each step
    # label -> (env step, value) of the last logged point of each run that failed part-way
    failures: dict[str, list[tuple[float, float]]] = field(default_factory=dict)


def _grid(n: int, max_cols: int) -> tuple[int, int]:
    cols = min(n, max_cols)
    return math.ceil(n / cols), cols


TITLE_SHARE = 0.96  # of its room (a panel's grid cell; the figure for a suptitle) a title may take
MIN_TITLE_FONTSIZE = 6.0


def _fit_text(text: plt.Text, room: float, renderer: object) -> None:
    """Wrap `text` at spaces (then shrink its font) until it is at most `room` pixels wide."""
    words = text.get_text().split()
    if not words or text.get_window_extent(renderer).width <= room:
        return
    for width in range(len(" ".join(words)) - 1, 0, -1):
        text.set_text(textwrap.fill(" ".join(words), width, break_long_words=False, break_on_hyphens=False))
        if text.get_window_extent(renderer).width <= room:
            return
    while text.get_fontsize() > MIN_TITLE_FONTSIZE and text.get_window_extent(renderer).width > room:
        text.set_fontsize(text.get_fontsize() - 0.5)


def _titles(fig: Figure) -> list[tuple[plt.Text, float]]:
    """Every visible title with the width it may take: a panel's, its grid cell's; the suptitle, the
    figure's."""
    out = []
    for ax in fig.axes:
        spec = ax.get_subplotspec() if ax.get_visible() else None
        if spec is not None and ax.get_title():
            span = spec.colspan.stop - spec.colspan.start
            out.append((ax.title, TITLE_SHARE * fig.bbox.width * span / spec.get_gridspec().ncols))
    if fig._suptitle is not None and fig._suptitle.get_text():
        out.append((fig._suptitle, TITLE_SHARE * fig.bbox.width))
    return out


def tight_layout(fig: Figure, rect: tuple[float, float, float, float] | None = None) -> None:
    """fig.tight_layout, with every title fitted first, so that none is cut off at the figure's edge or
    runs into its neighbour's (long arm labels, say): wrapped into its room, and once the panels are
    placed, into the room its centre leaves to the figure's edges."""
    renderer = fig.canvas.get_renderer()
    for text, room in _titles(fig):
        _fit_text(text, room, renderer)
    fig.tight_layout(rect=rect)
    moved = False
    for text, room in _titles(fig):
        box = text.get_window_extent(renderer)
        centre = (box.x0 + box.x1) / 2
        edge = TITLE_SHARE * 2 * min(centre - fig.bbox.x0, fig.bbox.x1 - centre)
        if box.width > edge:
            _fit_text(text, min(room, edge), renderer)
            moved = True
    if moved:
        fig.tight_layout(rect=rect)


def curve_figure(panels: list[CurvePanel], ylabel: str, suptitle: str, max_cols: int = 4) -> Figure:
    rows, cols = _grid(len(panels), max_cols)
    width = max(4.2 * cols, 7.0)
    fig, axes = plt.subplots(rows, cols, figsize=(width, 3.3 * rows + 0.8), squeeze=False)
    labels = sorted({label for p in panels for label in p.lines}, key=label_order)
    colors = colors_for(labels)
    for ax, panel in zip(axes.flat, panels, strict=False):
        for label in sorted(panel.lines, key=label_order):
            est = panel.lines[label]
            color = colors[label]
            ax.plot(panel.steps, est.point, color=color, lw=1.6, label=label)
            ax.fill_between(panel.steps, est.low, est.high, color=color, alpha=0.2, lw=0)
            if panel.failures.get(label):
                xs, ys = zip(*panel.failures[label], strict=True)
                ax.plot(xs, ys, ls="none", marker="x", ms=6, mew=1.6, color=color, gid=FAILED_MARK)
        ax.set_title(panel.title, fontsize=10)
        ax.set_xlabel("environment steps")
        ax.set_ylabel(ylabel, fontsize=8)
        ax.grid(alpha=0.3)
        ax.ticklabel_format(axis="x", style="sci", scilimits=(0, 0))
        note = panel.note
        ylim, off_scale = off_scale_lines(panel.lines)
        if ylim is not None:
            ax.set_ylim(*ylim)
            extremes = ", ".join(f"{label} {value:.3g}" for label, value in off_scale.items())
            note = f"{note}\noff scale: {extremes}" if note else f"off scale: {extremes}"
        if note:
            ax.text(0.02, 0.98, note, transform=ax.transAxes, va="top", fontsize=7, color="0.35")
    for ax in list(axes.flat)[len(panels) :]:
        ax.set_visible(False)
    height = fig.get_figheight()
    legend_rows = _legend(fig, labels, colors, width)
    fig.suptitle(suptitle, fontsize=11)
    # Keep the title and legend rows (about 0.3 inch each) above the panels.
    tight_layout(fig, rect=(0, 0, 1, 1 - (0.35 + 0.28 * legend_rows) / height))
    return fig


@dataclass
class LogPanel:
    """One subplot of positive values on a log axis against env steps: a line per label, and horizontal
    levels (value, what it marks) drawn across it."""

    title: str
    ylabel: str
    lines: dict[str, tuple[np.ndarray, np.ndarray]]  # label -> (steps, values)
    levels: list[tuple[float, str]] = field(default_factory=list)
    note: str = ""


LEVEL_STYLES = (":", "--", "-.")  # a panel's levels, lowest first


def log_figure(panels: list[LogPanel], suptitle: str, max_cols: int = 3) -> Figure:
    """Lines (with a marker per point: the values may be few per run) on a log y axis, one panel each;
    values that are not positive cannot be drawn there and are left out (the tables print them)."""
    rows, cols = _grid(len(panels), max_cols)
    width = max(4.4 * cols, 7.0)
    fig, axes = plt.subplots(rows, cols, figsize=(width, 3.4 * rows + 0.8), squeeze=False)
    labels = sorted({label for p in panels for label in p.lines}, key=label_order)
    colors = colors_for(labels)
    for ax, panel in zip(axes.flat, panels, strict=False):
        for label in sorted(panel.lines, key=label_order):
            steps, values = (np.asarray(a, dtype=float) for a in panel.lines[label])
            shown = np.where(values > 0, values, np.nan)
            ax.plot(steps, shown, color=colors[label], lw=1.4, marker="o", ms=2.5, label=label)
        for (value, text), style in zip(sorted(panel.levels), LEVEL_STYLES, strict=False):
            ax.axhline(value, color="0.2", ls=style, lw=0.9)
            ax.annotate(
                text,
                xy=(1.0, value),
                xycoords=("axes fraction", "data"),
                xytext=(-3, 2),
                textcoords="offset points",
                ha="right",
                va="bottom",
                fontsize=7,
                color="0.3",
            )
        ax.set_yscale("log")
        ax.set_title(panel.title, fontsize=10)
        ax.set_xlabel("environment steps")
        ax.set_ylabel(panel.ylabel, fontsize=8)
        ax.grid(alpha=0.3)
        ax.ticklabel_format(axis="x", style="sci", scilimits=(0, 0))
        if panel.note:
            ax.text(0.02, 0.02, panel.note, transform=ax.transAxes, va="bottom", fontsize=7, color="0.35")
    for ax in list(axes.flat)[len(panels) :]:
        ax.set_visible(False)
    height = fig.get_figheight()
    legend_rows = _legend(fig, labels, colors, width) if labels else 0
    fig.suptitle(suptitle, fontsize=11)
    tight_layout(fig, rect=(0, 0, 1, 1 - (0.35 + 0.28 * legend_rows) / height))
    return fig


OFF_SCALE_FACTOR = 10.0  # a line reaching this many times the other lines' span beyond them is off scale


def off_scale_lines(lines: dict[str, Estimate]) -> tuple[tuple[float, float] | None, dict[str, float]]:
    """y-limits fitting the other lines when some lines run far outside them (a diverging arm at -1e7
    beside returns in the thousands would flatten every other curve), and those lines' extreme values.

    A line is off scale when its band reaches more than OFF_SCALE_FACTOR times the other lines' joint span
    beyond that span. Nothing is clipped when no line, or more than half of them, would be.
    """
    ranges = {}
    for label, est in lines.items():
        values = np.concatenate([np.asarray(est.low, float), np.asarray(est.high, float)])
        values = values[np.isfinite(values)]
        if values.size:
            ranges[label] = (float(values.min()), float(values.max()))
    off: dict[str, float] = {}
    for label, (lo, hi) in ranges.items():
        others = [r for other, r in ranges.items() if other != label]
        if not others:
            continue
        o_lo, o_hi = min(r[0] for r in others), max(r[1] for r in others)
        span = max(o_hi - o_lo, 1e-12)
        if o_lo - lo > OFF_SCALE_FACTOR * span:
            off[label] = lo
        elif hi - o_hi > OFF_SCALE_FACTOR * span:
            off[label] = hi
    if not off or 2 * len(off) > len(ranges):
        return None, {}
    kept = [r for label, r in ranges.items() if label not in off]
    lo, hi = min(r[0] for r in kept), max(r[1] for r in kept)
    margin = 0.05 * max(hi - lo, 1e-12)
    return (lo - margin, hi + margin), off


def _legend(fig: Figure, labels: list[str], colors: dict[str, str], width: float) -> int:
    handles = [plt.Line2D([], [], color=colors[label], lw=2) for label in labels]
    longest = max(len(label) for label in labels)
    # inches per entry at fontsize 9: handle and spacing about 0.8, a character about 0.07
    ncol = max(1, min(len(labels), int(width / (0.8 + 0.07 * longest))))
    fig.legend(
        handles,
        labels,
        loc="upper center",
        ncol=ncol,
        fontsize=9,
        frameon=False,
        bbox_to_anchor=(0.5, 1 - 0.3 / fig.get_figheight()),
    )
    return math.ceil(len(labels) / ncol)


_NUMBER = re.compile(r"(\d+(?:\.\d+)?(?:e[+-]?\d+)?)")


def label_order(label: str) -> tuple[int, tuple[str | float, ...]]:
    """MADPO first, then the baselines in the paper's order, then anything else; within one algorithm the
    labels in order, with the numbers in them compared as numbers ('MADPO σ=3' before 'MADPO σ=10')."""
    order = ["madpo", "happo", "hatrpo", "mappo", "a2po"]
    head = label.split(" ")[0].lower()
    # re.split with a group alternates text and number: positions keep their type, so tuples compare
    parts = _NUMBER.split(label)
    key = tuple(float(part) if i % 2 else part for i, part in enumerate(parts))
    return (order.index(head) if head in order else len(order), key)


def interval_figure(
    estimates: dict[str, Estimate],
    metric_names: list[str],
    xlabel: str,
    suptitle: str,
    chance: float | None = None,
) -> Figure:
    """Horizontal 95 % CI bars, one panel per metric, one row per label (rliable's interval plot).

    `chance`: draw a dotted line at this value (0.5 for probability of improvement)."""
    labels = sorted(estimates, key=label_order)
    colors = colors_for(labels)
    cols = len(metric_names)
    # room on the left for the longest label (about 0.08 inch a character), beyond the usual 1.5 inches
    label_room = max(0.0, 0.08 * max((len(label) for label in labels), default=0) - 1.5)
    width = max(3.3 * cols, 6.0) + label_room
    fig, axes = plt.subplots(1, cols, figsize=(width, 0.45 * len(labels) + 1.6), squeeze=False)
    for j, (ax, name) in enumerate(zip(axes.flat, metric_names, strict=True)):
        for i, label in enumerate(labels):
            est = estimates[label]
            ax.barh(i, est.high[j] - est.low[j], left=est.low[j], height=0.6, color=colors[label], alpha=0.75)
            ax.vlines(est.point[j], i - 0.3, i + 0.3, color="k", lw=1.2)
        if chance is not None:
            ax.axvline(chance, color="0.4", ls=":", lw=1)
        ax.set_yticks(range(len(labels)))
        ax.set_yticklabels(labels if j == 0 else [""] * len(labels))
        ax.invert_yaxis()  # first label on top
        ax.set_title(name, fontsize=10)
        ax.grid(axis="x", alpha=0.3)
    fig.supxlabel(xlabel, fontsize=9)
    fig.suptitle(suptitle, fontsize=11)
    tight_layout(fig)
    return fig


def profile_figure(taus: np.ndarray, profiles: dict[str, Estimate], xlabel: str, suptitle: str) -> Figure:
    labels = sorted(profiles, key=label_order)
    colors = colors_for(labels)
    fig, ax = plt.subplots(figsize=(5.5, 4.0))
    for label in labels:
        est = profiles[label]
        ax.plot(taus, est.point, color=colors[label], lw=1.6, label=label)
        ax.fill_between(taus, est.low, est.high, color=colors[label], alpha=0.2, lw=0)
    ax.set_xlabel(xlabel + r" ($\tau$)")
    ax.set_ylabel(r"fraction of runs with score > $\tau$")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, frameon=False)
    ax.set_title(suptitle, fontsize=10)
    tight_layout(fig)
    return fig


def sensitivity_figure(
    values: list[str],
    estimates: list[Estimate],
    xlabel: str,
    ylabel: str,
    suptitle: str,
    reference: tuple[str, Estimate] | None = None,
) -> Figure:
    """Final IQM with 95 % CI against a studied value; the baseline's IQM as a line with its band."""
    fig, ax = plt.subplots(figsize=(5.2, 3.8))
    x = np.arange(len(values))
    point = np.array([e.point[0] for e in estimates])
    low = np.array([e.low[0] for e in estimates])
    high = np.array([e.high[0] for e in estimates])
    color = ALGORITHM_COLORS["madpo"]
    numeric = all(_is_number(v) for v in values)  # join the points only when the values are ordered numbers
    ax.errorbar(
        x,
        point,
        yerr=[point - low, high - point],
        fmt="o-" if numeric else "o",
        color=color,
        capsize=4,
        label="MADPO",
    )
    if reference is not None:
        name, est = reference
        ref_color = ALGORITHM_COLORS.get(name.lower(), "k")
        ax.axhline(est.point[0], color=ref_color, ls="--", lw=1.2, label=f"{name} (IQM, 95% CI)")
        ax.axhspan(est.low[0], est.high[0], color=ref_color, alpha=0.12, lw=0)
    ax.set_xticks(x)
    ax.set_xticklabels(values)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel, fontsize=8)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, frameon=False)
    ax.set_title(suptitle, fontsize=10)
    tight_layout(fig)
    return fig


@dataclass
class PairedPanel:
    """One subplot of paired differences (one pair of arms): per task, the per-seed differences as points
    beside their mean with its CI (None: too few pairs for one), then the across-task estimate."""

    title: str
    tasks: list[str]
    differences: list[np.ndarray]
    means: list[Estimate | None]
    overall: Estimate | None = None
    overall_label: str = "across tasks"
    color: str = ALGORITHM_COLORS["madpo"]


def paired_figure(panels: list[PairedPanel], ylabel: str, suptitle: str, max_cols: int = 2) -> Figure:
    """Per panel and task, the per-seed differences (points) and their mean with 95 % CI (black diamond),
    the across-task estimate last, and zero as a dashed line."""
    rows, cols = _grid(len(panels), max_cols)
    slots = max(len(p.tasks) + 1 for p in panels)
    panel_width = max(4.5, 0.8 * slots + 1.4)
    fig, axes = plt.subplots(rows, cols, figsize=(panel_width * cols, 3.9 * rows + 0.7), squeeze=False)
    for ax, panel in zip(axes.flat, panels, strict=False):
        ax.axhline(0.0, color="0.3", ls="--", lw=1.0)
        for i, (diffs, est) in enumerate(zip(panel.differences, panel.means, strict=True)):
            diffs = np.asarray(diffs, dtype=float)
            if diffs.size:
                offsets = np.linspace(-0.22, 0.08, diffs.size) if diffs.size > 1 else np.array([-0.07])
                ax.plot(i + offsets, diffs, ls="none", marker="o", ms=4, alpha=0.7, color=panel.color)
            if est is not None:
                _mean_with_ci(ax, i + 0.22, est)
        if panel.overall is not None:
            _mean_with_ci(ax, len(panel.tasks), panel.overall)
        ax.set_xticks(range(len(panel.tasks) + 1))
        ax.set_xticklabels([*panel.tasks, panel.overall_label], rotation=30, ha="right", fontsize=8)
        ax.set_xlim(-0.6, len(panel.tasks) + 0.6)
        ax.set_title(panel.title, fontsize=10)
        ax.set_ylabel(ylabel, fontsize=8)
        ax.grid(axis="y", alpha=0.3)
    for ax in list(axes.flat)[len(panels) :]:
        ax.set_visible(False)
    handles = [
        plt.Line2D([], [], ls="none", marker="o", ms=4, color="0.45"),
        plt.Line2D([], [], ls="none", marker="D", ms=5, color="k"),
    ]
    fig.legend(
        handles,
        ["per-seed difference", "mean, 95% CI"],
        loc="upper center",
        ncol=2,
        fontsize=9,
        frameon=False,
        bbox_to_anchor=(0.5, 1 - 0.3 / fig.get_figheight()),
    )
    fig.suptitle(suptitle, fontsize=11)
    tight_layout(fig, rect=(0, 0, 1, 1 - 0.65 / fig.get_figheight()))
    return fig


def _mean_with_ci(ax: plt.Axes, x: float, est: Estimate) -> None:
    point, low, high = (float(np.asarray(v).reshape(-1)[0]) for v in (est.point, est.low, est.high))
    ax.errorbar(
        [x], [point], yerr=[[point - low], [high - point]], fmt="D", ms=5, color="k", capsize=3, lw=1.2
    )


def describe(fig: Figure) -> dict[str, list]:
    """What a figure shows: visible panel titles, legend entries, and per panel the number of drawn
    lines and bars holding finite data and of failed runs marked (for the report's summary and tests)."""
    axes = [ax for ax in fig.axes if ax.get_visible()]
    legends = [*fig.legends, *(ax.get_legend() for ax in axes if ax.get_legend() is not None)]
    drawn = []
    for ax in axes:
        lines = [ln for ln in ax.get_lines() if np.isfinite(np.asarray(ln.get_ydata(), dtype=float)).any()]
        drawn.append(len(lines) + len(ax.patches) + len(ax.collections))
    return {
        "panels": [" ".join(ax.get_title().split("\n")) for ax in axes],  # as written, unwrapped
        "legend": [t.get_text() for legend in legends for t in legend.get_texts()],
        "artists": drawn,
        "failed_marks": [
            sum(len(ln.get_xdata()) for ln in ax.get_lines() if ln.get_gid() == FAILED_MARK) for ax in axes
        ],
    }


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def save(fig: Figure, stem: str, directory: Path) -> list[str]:
    """Write <stem>.png and <stem>.pdf into `directory`; returns the file names."""
    names = []
    for ext in ("png", "pdf"):
        fig.savefig(directory / f"{stem}.{ext}", dpi=130 if ext == "png" else None)
        names.append(f"{stem}.{ext}")
    plt.close(fig)
    return names
