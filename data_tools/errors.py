"""The one exception type of data_tools: errors a user can cause (a bad file, a missing
folder, an unknown name). Messages name the file, line or key; the CLI prints them
without a traceback."""


class DataError(Exception):
    """Bad or missing input data, or an unknown name in a data-related setting."""
