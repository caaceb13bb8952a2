"""The papers' studies on the UFCMT model (issue 11; docs/scenarios.md).

Importable functions, each returning a result object with ``to_json()`` and
``plot(path=None, show_plot=False)``, and ``write_outputs(result, out_dir)``:

* :func:`scenarios.cutting.run_cutting` -- force pulse train, tool-tip response, peaks;
* :func:`scenarios.surface.run_surface` -- height map, PSD1 PV, eq. 28 Tables 1-2;
* :func:`scenarios.improvement.run_improvement` -- hinge 30 k_z before/after;
* :func:`scenarios.bending.run_bending` -- FDM centrifugal bending vs the closed form;
* :func:`scenarios.ambient.run_ambient` -- Welch, trigonometric series, isolation;
* :func:`scenarios.sweep.run_scenario_sweep` -- parameter studies (mstmm.sweep);
* :func:`scenarios.report.run_all` -- everything and one HTML report.

Time simulations go through the FMU in FMPy (``engine="fmu"``) or ``mstmm``
(``engine="library"``), :mod:`scenarios.engine`. Published figures: :mod:`scenarios.reference`.
"""
