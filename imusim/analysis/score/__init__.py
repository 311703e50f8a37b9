"""Scoring a navigation solution against the truth (``docs/score.md``).

* :mod:`~imusim.analysis.score.solution`, :mod:`~imusim.analysis.score.columns`: reading a
  solution and checking every value it holds;
* :mod:`~imusim.analysis.score.covariance`: the positive-definite check, row by row;
* :mod:`~imusim.analysis.score.score`: errors, CEP, NEES and the consistency verdict;
* :mod:`~imusim.analysis.score.report`: the text report and the plots.
"""
