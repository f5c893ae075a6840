"""A run's scores as the report and the plots read them: averages over actions, per
action, merged across runs, and back as a protocol result."""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np

from data_tools import protocol

SHORT = protocol.SHORT_TERM_MS


LONG = protocol.LONG_TERM_MS


ALL = protocol.HORIZONS_MS


def average(result: dict, windows: str = "srnn8", metric: str = "euler") -> dict[int, float]:
    """A run's average over actions at its horizons: {ms: value}."""
    scores = result["scoring"]["scores"].get(windows, {}).get(metric)
    if not scores:
        return {}
    return {int(ms): v for ms, v in scores["average"].items()}


def per_action(result: dict, action: str, windows: str = "srnn8") -> dict[int, float]:
    vals = result["scoring"]["scores"][windows]["euler"]["actions"].get(action)
    return {int(ms): v for ms, v in vals.items()} if vals else {}


def n_actions(result: dict, windows: str = "srnn8") -> int:
    return len(result["scoring"]["scores"][windows]["euler"]["actions"])


def merged(results: Iterable[dict], key: str, value, **kw) -> dict[str, dict[int, float]]:
    """Measured rows whose ``key`` is ``value``: label -> values, a short-term and a
    long-term run of the same label filling one row."""
    rows: dict[str, dict[int, float]] = {}
    for r in results:
        if r.get(key) == value:
            rows.setdefault(r["row"], {}).update(average(r, **kw))
    return rows


def mean_of(vals: Mapping[int, float], horizons: Iterable[int]) -> float | None:
    got = [vals[ms] for ms in horizons if ms in vals]
    return float(np.mean(got)) if got else None


def protocol_result(result: dict, windows: str = "srnn8", metric: str = "euler"):
    """A run's score rebuilt as a :class:`data_tools.protocol.ProtocolResult`."""
    s = result["scoring"]["scores"][windows][metric]
    return protocol.ProtocolResult(
        s["subject"],
        s["windows"],
        s["metric"],
        tuple(s["horizons_ms"]),
        {a: {int(ms): v for ms, v in vals.items()} for a, vals in s["actions"].items()},
        {},
        dict(s["unscored"]),
        curves={a: np.asarray(c) for a, c in s["curves"].items()},
        name=result["name"],
    )
