"""Studies: a study as data and its tasks (``study.py``), its runs as a task kind
(``runs.py``), their identity (``identity.py``) and the reference-optimum search."""
