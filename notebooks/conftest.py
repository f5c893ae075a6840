"""nbval settings for the lessons: what a stored output is not compared on.

Text on stderr (tqdm's progress bars, warnings) is never compared: it carries timings,
and a warning's text names a temporary file of the kernel. Everything on stdout and
every returned value is compared, pictures through the ``text/plain`` beside them.
"""


def pytest_collectstart(collector):
    if collector.path is not None and collector.path.suffix == ".ipynb":
        collector.skip_compare += ("stderr",)
