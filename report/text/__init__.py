"""Room ``text``: tables as data, sentences, and their writers (Markdown, LaTeX, CSV,
HTML), from the numbers of :mod:`report.stats`."""
