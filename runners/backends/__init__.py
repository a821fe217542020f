"""Backends: one solve interface (``solve.py``, the record in ``result.py``, presets in
``preset.py``) and the solver adapters with their registry (``base.py``)."""
