"""The integrator model behind the time-run settings: ``generalized_alpha_mode`` must be
what exudyn's generalised-alpha solver does to a mode, or the step chosen from it is
not justified.  An exudyn mass on a spring (and damper) rings freely; its sampled
response obeys the two-term recursion of the principal roots once the spurious root
has decayed, and the roots fitted to it give exudyn's own frequency and damping of the
discrete solution.  The shifts are large at these steps (0.75 % to 5 % in frequency),
so a formula of the wrong scheme (e.g. Newmark, or Chung-Hulbert with other alphas)
fails by far more than the tolerance, which is round-off of the fit."""

import numpy as np
import pytest

from crosscheck.stepchoice import generalized_alpha_mode


def _exudyn_sdof(omega, zeta, h, rho, n=400):
    import exudyn as exu
    import exudyn.itemInterface as eii
    exu.config.printToConsole = False
    SC = exu.SystemContainer()
    mbs = SC.AddSystem()
    nd = mbs.AddNode(eii.Node1D(referenceCoordinates=[0.0], initialCoordinates=[1e-3]))
    mbs.AddObject(eii.ObjectMass1D(nodeNumber=nd, mass=1.0))
    mg = mbs.AddMarker(eii.MarkerNodeCoordinate(nodeNumber=mbs.AddNode(eii.NodePointGround()),
                                                coordinate=0))
    mn = mbs.AddMarker(eii.MarkerNodeCoordinate(nodeNumber=nd, coordinate=0))
    mbs.AddObject(eii.ObjectConnectorCoordinateSpringDamper(
        markerNumbers=[mg, mn], stiffness=omega ** 2, damping=2 * zeta * omega))
    s = mbs.AddSensor(eii.SensorNode(nodeNumber=nd, storeInternal=True,
                                     outputVariableType=exu.OutputVariableType.Coordinates))
    mbs.Assemble()
    sim = exu.SimulationSettings()
    sim.timeIntegration.numberOfSteps = n
    sim.timeIntegration.endTime = n * h
    sim.timeIntegration.generalizedAlpha.spectralRadius = rho
    sim.solutionSettings.writeSolutionToFile = False
    sim.solutionSettings.sensorsWritePeriod = h
    mbs.SolveDynamic(sim, solverType=exu.DynamicSolverType.GeneralizedAlpha)
    q = mbs.GetSensorStoredData(s)[20:, 1]          # the spurious root has decayed
    a, b = np.linalg.lstsq(np.column_stack([q[1:-1], q[:-2]]), q[2:], rcond=None)[0]
    lam = np.roots([1.0, -a, -b])
    sh = np.log(lam[np.argmax(lam.imag)]) / h
    return abs(sh), -sh.real / abs(sh)


@pytest.mark.parametrize("omega_h, zeta, rho", [(0.3, 0.0, 0.9), (0.3, 0.05, 0.9),
                                                (0.8, 0.02, 0.9), (0.5, 0.01, 0.6)])
def test_generalized_alpha_mode_is_exudyns(omega_h, zeta, rho):
    omega = 2 * np.pi * 100.0
    h = omega_h / omega
    w_ex, z_ex = _exudyn_sdof(omega, zeta, h, rho)
    w, z = generalized_alpha_mode(np.array([omega]), np.array([zeta]), h, rho)
    assert w_ex / omega - 1 < -1e-3                   # a real period elongation
    assert w[0] == pytest.approx(w_ex, rel=1e-7)
    assert z[0] == pytest.approx(z_ex, rel=1e-5, abs=1e-8)


def test_small_steps_converge_to_the_mode():
    """(omega h)^2 / 12 period elongation for small steps (second order)."""
    omega = np.array([1.0])
    for h in (1e-2, 5e-3):
        w, z = generalized_alpha_mode(omega, np.array([0.0]), h, 0.9)
        assert 1 - w[0] == pytest.approx(h ** 2 / 12, rel=0.1)
        assert z[0] < 1e-5
