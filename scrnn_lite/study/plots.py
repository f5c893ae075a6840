"""The study's plots: errors by horizon, per action, srnn8 against srnn256, the
validation curves and SC-RNN's readings, each a PNG beside ``report.md``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from data_tools import protocol
from data_tools.h36m import ACTIONS

from .runs import base_name
from .scores import average, protocol_result

PLOTS = (
    "errors_average.png",
    "errors_per_action.png",
    "errors_scrnn.png",
    "windows.png",
    "mpjpe.png",
    "validation.png",
)


def main_runs(results: dict[str, dict], base: str) -> dict[str, dict]:
    """Baselines, SC-RNN, its comparison base and the long-term runs."""
    return {
        k: r
        for k, r in results.items()
        if r["group"] in ("baseline", "scrnn", "long-term") or k == base
    }


def scrnn_runs(results: dict[str, dict]) -> dict[str, dict]:
    return {k: r for k, r in results.items() if k.startswith("scrnn") and r["term"] == "short"}


def _axes(figsize=(6.0, 4.0)):
    """Axes whose colours run through 20 (the study has more runs than the default 10)."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=figsize)
    ax.set_prop_cycle(color=plt.cm.tab20.colors)
    return fig, ax


def _save(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.savefig(path, dpi=100, bbox_inches="tight")
    plt.close(fig)
    return path


def plot_averages(results: dict[str, dict], path: Path, metric: str = "euler", title=""):
    from ..viz import plot_error_curves

    _, ax = _axes()
    plot_error_curves({k: protocol_result(r, metric=metric) for k, r in results.items()}, ax=ax)
    if title:
        ax.set_title(title)
    return _save(ax.figure, path)


def plot_per_action(results: dict[str, dict], path: Path) -> Path:
    import matplotlib.pyplot as plt

    actions = [
        a
        for a in ACTIONS
        if any(a in r["scoring"]["scores"]["srnn8"]["euler"]["curves"] for r in results.values())
    ]
    cols = 4
    rows = max(1, -(-len(actions) // cols))
    fig, axes = plt.subplots(
        rows, cols, figsize=(4 * cols, 3 * rows), squeeze=False, layout="constrained"
    )
    for ax, a in zip(axes.flat, actions):
        ax.set_prop_cycle(color=plt.cm.tab20.colors)
        for name, r in results.items():
            c = r["scoring"]["scores"]["srnn8"]["euler"]["curves"].get(a)
            if c:
                ax.plot(protocol.FRAME_MS * np.arange(1, len(c) + 1), c, lw=1.2, label=name)
        ax.set_title(a)
        ax.set_xlabel("ms")
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(actions) :]:
        ax.axis("off")
    axes.flat[0].set_ylabel("Euler-angle error (rad)")
    axes.flat[0].legend(fontsize=7)
    fig.suptitle("error against prediction time, per action (srnn8)")
    return _save(fig, path)


def plot_windows(results: dict[str, dict], path: Path) -> Path:
    """Each run's average at each horizon: srnn8 (x) against srnn256 (y)."""

    fig, ax = _axes((5, 5))
    top = 0.0
    for name, r in results.items():
        a8, a256 = average(r), average(r, "srnn256")
        hs = [ms for ms in a8 if ms in a256]
        if hs:
            ax.scatter([a8[ms] for ms in hs], [a256[ms] for ms in hs], s=14, label=name)
            top = max(top, *(a8[ms] for ms in hs), *(a256[ms] for ms in hs))
    ax.plot([0, top * 1.05], [0, top * 1.05], color="grey", lw=0.8)
    ax.set_xlabel("srnn8 (rad)")
    ax.set_ylabel("srnn256 (rad)")
    ax.set_title("8 against 256 windows: average at each horizon")
    ax.legend(fontsize=7)
    return _save(fig, path)


def panels(results: dict[str, dict], base: str) -> list[tuple[str, list[str]]]:
    """The study's runs in groups small enough to read on one axes: each group of
    comparisons beside the run it changes, then the long-term runs."""
    by_group: dict[str, list[str]] = {}
    for k, r in results.items():
        g = "long" if r["term"] == "long" else r["group"]
        by_group.setdefault(g, []).append(k)
    with_base = [base] if base in results else []
    changes = by_group.get("ablation", []) + by_group.get("order", [])
    out = [
        ("models", by_group.get("baseline", []) + by_group.get("scrnn", []) + with_base),
        ("ablations and orders", with_base + changes),
        ("readings", with_base + [k for k in by_group.get("reading", []) if k != base]),
        ("long term", by_group.get("long", [])),
    ]  # fmt: skip
    return [(t, names) for t, names in out if set(names) - set(with_base)]


def _grid(n: int, size=(6.0, 4.0)):
    import matplotlib.pyplot as plt

    cols = min(n, 2)
    rows = -(-n // cols)
    fig, axes = plt.subplots(
        rows, cols, figsize=(size[0] * cols, size[1] * rows), squeeze=False, layout="constrained"
    )
    for ax in axes.flat:
        ax.set_prop_cycle(color=plt.cm.tab10.colors)
    for ax in list(axes.flat)[n:]:
        ax.axis("off")
    return fig, list(axes.flat)[:n]


def plot_validation(results: dict[str, dict], path: Path, base: str) -> Path:
    """Validation error against step, a panel per group of runs (:func:`panels`); the
    short-term panels show zero-velocity's level, the long-term one is over 560-1000 ms."""
    groups = [
        (t, [k for k in names if results[k]["training"]["validation"]])
        for t, names in panels(results, base)
    ]
    groups = [(t, names) for t, names in groups if names]
    zv = results.get("zero-velocity", {}).get("training", {}).get("validation")
    fig, axes = _grid(max(1, len(groups)))
    for ax, (title, names) in zip(axes, groups):
        long = title == "long term"
        if zv and not long:
            ax.axhline(zv[0][1], color="black", ls="--", lw=1, label="zero-velocity")
        for name in names:
            curve = results[name]["training"]["validation"]
            if name != "zero-velocity":
                ax.plot([c[0] for c in curve], [c[1] for c in curve], marker="o", ms=2, label=name)
        hz = "560-1000 ms" if long else "80-400 ms"
        ax.set_xlabel("step")
        ax.set_ylabel(f"S11 validation error (rad, mean {hz})")
        ax.set_title(title)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("validation during training (the selected checkpoint is each curve's minimum)")
    return _save(fig, path)


def plot_scrnn(results: dict[str, dict], path: Path, base: str) -> Path:
    """SC-RNN's ablations and orders, and its readings: error against prediction time,
    each panel with its base and zero-velocity."""
    from ..viz import plot_error_curves

    groups = [
        (t, names)
        for t, names in panels(results, base)
        if t in ("ablations and orders", "readings")
    ]
    fig, axes = _grid(max(1, len(groups)))
    for ax, (title, names) in zip(axes, groups):
        shown = (["zero-velocity"] if "zero-velocity" in results else []) + names
        plot_error_curves({k: protocol_result(results[k]) for k in shown}, ax=ax)
        ax.set_xlim(0, 420)  # short-term runs: zero-velocity's long tail would hide them
        ax.set_title(f"SC-RNN: {title}")
    return _save(fig, path)


def write_plots(study, results: dict[str, dict]) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg", force=False)
    out, paths = study.out, []
    if not results:
        return paths
    main = main_runs(results, base_name(study.preset))
    if main:
        paths.append(
            plot_averages(
                main,
                out / "errors_average.png",
                title="error against prediction time, mean over actions",
            )
        )
        paths.append(plot_per_action(main, out / "errors_per_action.png"))
        paths.append(
            plot_averages(
                main,
                out / "mpjpe.png",
                metric="mpjpe_mm",
                title="MPJPE against prediction time (srnn8)",
            )
        )
    if scrnn_runs(results):
        paths.append(plot_scrnn(results, out / "errors_scrnn.png", base_name(study.preset)))
    paths.append(plot_windows(results, out / "windows.png"))
    paths.append(plot_validation(results, out / "validation.png", base_name(study.preset)))
    return paths
