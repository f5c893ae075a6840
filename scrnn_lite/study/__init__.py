"""The study behind ``REPRODUCTION.md`` (``scrnn reproduce``): its presets, its runs, running
them one at a time or side by side, and the report. It may import the model, training and
evaluation; nothing outside the command line imports it.

- ``presets``: the budgets and readings (``--preset``) and the core set;
- ``runs``: the named runs, the config of each, and the record a finished run leaves;
- ``running``: one run after another (train, score, record), :class:`Study`;
- ``jobs``: ``--jobs N`` runs side by side, each a process with its share of the cores;
- ``start``: ``reproduce()``, the entry of ``scrnn reproduce``;
- ``scores``, ``report``, ``plots``: ``report.md``, ``results.json`` and the plots, from
  the runs' records alone;
- ``throughput``: the training throughput that sizes the presets.
"""

from .presets import CORE, PRESETS, UNTRAINED, Preset, preset
from .running import Study
from .runs import RESULTS, StudyRun, command, select, study_runs
from .start import reproduce

__all__ = [
    "CORE",
    "PRESETS",
    "RESULTS",
    "UNTRAINED",
    "Preset",
    "Study",
    "StudyRun",
    "command",
    "preset",
    "reproduce",
    "select",
    "study_runs",
]
