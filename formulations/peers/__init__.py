"""Peer formulations of the IDTO mission: the same start and end states, aircraft,
limits, spheres and objective, written as the field would write them instead (direct
collocation, a richer B-spline path). Each builds a Drake ``MathematicalProgram`` that
any fitting Drake solver can solve (:mod:`runners.studies.peers`), and every solution is judged
by the one dense judge, :func:`formulations.audit.judge_path`.
"""
