"""The report floor: everything written from a results store, reading logged data only
(tables, figures, pages, findings, the mission report and its replay)."""
