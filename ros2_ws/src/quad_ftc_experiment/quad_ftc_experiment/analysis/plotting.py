"""matplotlib for the reports, headless: the one place that selects the Agg backend."""

from __future__ import annotations


def pyplot():
    """``matplotlib.pyplot`` on the Agg backend (no display; imported on first use, since
    matplotlib is slow to import and most runs draw nothing)."""
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    return plt
