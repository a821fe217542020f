"""Room ``stats``: numbers only (intervals, tests, rankings, verdicts, fingerprint
distances, the mission and peers statistics), from the frames of :mod:`report.stores`."""
