"""The one exception type of scrnn_lite: errors a user can cause (an unknown config key or
value, a checkpoint from another config or version, a bad flag). Messages name the key,
file or flag; the CLI prints them without a traceback."""


class ConfigError(Exception):
    """A bad configuration, checkpoint or command-line value."""


class TrainingStopped(Exception):
    """Training stopped on purpose (a NaN or Inf loss); the last good checkpoint is kept."""


class RunFileWarning(UserWarning):
    """A file of a run folder was repaired (a log line cut short by a kill)."""


class PackageWarning(UserWarning):
    """An optional part of the work is skipped: a package it needs does not import."""
