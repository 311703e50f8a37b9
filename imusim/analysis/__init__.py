"""What is done with datasets: the checks that give verdicts and the reference filter.

* :mod:`~imusim.analysis.roundtrip`: what ``imusim verify`` flies, and its bounds;
* :mod:`~imusim.analysis.allan`: the overlapping Allan deviation;
* :mod:`~imusim.analysis.montecarlo`: the error-state model against Monte Carlo runs;
* :mod:`~imusim.analysis.score`: a navigation solution against the truth, with its verdict;
* :mod:`~imusim.analysis.filter`: the reference GNSS/INS filter;
* :mod:`~imusim.analysis.trackplot`: a picture of a dataset (its path with the GNSS fixes).
"""
