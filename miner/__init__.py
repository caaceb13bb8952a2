"""The second machine of the project: the Epiroc Mobile Miner 22H load model.

Modules: :mod:`miner.model` (sympy derivation, generated code), :mod:`miner.params`
(model file), :mod:`miner.loads` (CSM cutter loads), :mod:`miner.simulate` (batched RK4),
:mod:`miner.modal` (modal analysis three ways, calibration), :mod:`miner.fatigue`
(rainflow DELs), :mod:`miner.studies` (parametric studies 1-4), :mod:`miner.report`
(plots, HTML report), :mod:`miner.cli` (``ufcmt miner ...``).  See docs/miner.md.
"""
