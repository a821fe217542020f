"""Room ``figures``: every figure of every page, drawn on :class:`matplotlib.figure.Figure`
objects through one palette and one set of captions; the only room that imports matplotlib."""
