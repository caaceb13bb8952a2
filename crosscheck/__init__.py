"""Cross-checking harness: MSTMM and its FMU against independent engines.

* :mod:`crosscheck.exudyn_model` -- an exudyn 1.13 model generated from any model file;
* :mod:`crosscheck.modal` -- frequencies, MAC and the beam-mesh convergence study;
* :mod:`crosscheck.timeresp` -- time responses four ways (exudyn, FMU, MSTMM, control);
* :mod:`crosscheck.stepchoice` -- their step and exudyn beam mesh from a predicted error;
* :mod:`crosscheck.reductions` -- python-control Hankel singular values, balanced and
  modal truncation, FRF error against order;
* :mod:`crosscheck.compare` -- cases as data and structured verdicts;
* :mod:`crosscheck.run`, :mod:`crosscheck.cli`, :mod:`crosscheck.html` -- the harness,
  ``ufcmt crosscheck`` and its HTML report.
"""
