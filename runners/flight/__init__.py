"""Flight: a planner in the loop of a Drake simulation (``closed_loop.py``), the
controllers that fly its plans (``controllers.py``) and mission studies (``missions.py``)."""
