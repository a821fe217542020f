"""Room ``pages``: one module per page kind (study, comparison, ablation, fingerprint,
mission, peers), each published by :func:`report.pages.publish.publish`."""
