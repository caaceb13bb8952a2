"""The FMU against the library: time responses, static compliance, FRF, re-solve.

Sources of the reference values: the library's own modal state space and simulation
(``mstmm.response.modal_state_space``, ``mstmm.simulate.simulate``, an eigen solve
independent of the FMU's precomputed basis); the direct transfer-matrix FRF
(``mstmm.response.frf_direct``, no modal superposition); ``ufcmt modes`` on a model file
with the changed stiffness (waviness paper sec. 5: tool-holder hinge 30 stiffened from
9.5e7 to 1.2e8 N/m).
"""

import json

import numpy as np
import pytest
from fmpy import read_csv, simulate_fmu

from conftest import FMAX_HZ, Slave, holder_mode, library_state_space, ufcmt_system
from fmu_src.crosscheck_files import standard_excitation
from mstmm.simulate import simulate

TWO_PI = 2 * np.pi


def _structured(t, names, u):
    arr = np.zeros(len(t), dtype=[("time", float)] + [(n, float) for n in names])
    arr["time"] = t
    for j, n in enumerate(names):
        arr[n] = u[:, j]
    return arr


def _rel_err(a, b):
    """max |a - b| / max |b| per channel."""
    return np.abs(a - b).max(axis=0) / np.abs(b).max(axis=0)


def test_fmu_reproduces_the_library_simulation(ufcmt_fmu):
    # Same modal state-space model, two implementations of the exact ZOH recursion
    # (dense expm pair per step in the FMU, one lfilter per modal pair in the library):
    # agreement to 1e-9 of each channel's peak (the issue's figure; measured ~1e-11).
    ss = library_state_space()
    dt, n = 1e-4, 3001
    t = np.arange(n) * dt
    u = standard_excitation(ufcmt_system(), t)
    ref = simulate(ss, dt, u, feedthrough="previous")
    res = simulate_fmu(str(ufcmt_fmu.fmu), input=_structured(t, ss.inputs, u),
                       stop_time=t[-1], step_size=dt, output_interval=dt,
                       output=ss.outputs)
    assert res.shape[0] == n
    y = np.column_stack([res[o] for o in ss.outputs])
    err = _rel_err(y, ref.y)
    assert err.max() <= 1e-9, dict(zip(ss.outputs, err))


def test_crosscheck_files_validate_a_fresh_fmu(ufcmt_fmu):
    # FMI Cross-Check files written beside the FMU by the build; FMPy's cross-check
    # validation (fmpy.cross_check.validate_result) must report no problem, and the
    # result must equal the reference to 1e-9 of each channel's peak.
    from fmpy.cross_check import validate_result
    files = ufcmt_fmu.crosscheck
    opts = dict(line.split(",") for line in open(files["opt"]).read().splitlines())
    opts = {k.strip(): float(v) for k, v in opts.items()}
    inp, ref = read_csv(files["in"]), read_csv(files["ref"])
    res = simulate_fmu(str(ufcmt_fmu.fmu), input=inp, start_time=opts["StartTime"],
                       stop_time=opts["StopTime"], step_size=opts["StepSize"],
                       output_interval=opts["StepSize"], relative_tolerance=opts["RelTol"],
                       output=list(ref.dtype.names[1:]))
    assert validate_result(res, ref, opts["StartTime"], opts["StopTime"]) is None
    for name in ref.dtype.names[1:]:
        assert np.abs(res[name] - ref[name]).max() <= 1e-9 * np.abs(ref[name]).max(), name


def test_static_compliance_equals_the_direct_solution(ufcmt_dir):
    # One exact-ZOH step of 1000 s with a constant input leaves only the static
    # deflection (the slowest mode decays by exp(-zeta w1 1000) = exp(-936)); it must
    # equal the direct transfer-matrix solution at omega = 0 (frf_direct, relative
    # outputs), to 1e-9 (round-off of the static residual construction, H0 exact).
    from mstmm.response import frf_direct
    system = ufcmt_system()
    outs = ["tip_rel_x", "tip_rel_y", "tip_rel_z"]
    H0 = frf_direct(system, [0.0], outputs=outs)
    for j, name in enumerate(H0.inputs):
        s = Slave(ufcmt_dir, f"static_{name}").init()
        u = np.zeros(len(s.inputs))
        u[s.inputs.index(name)] = 1.0
        s.run([u], 1000.0)
        got = np.array(s.real(*outs))
        s.free()
        want = H0.values[0, :, j].real
        assert np.abs(got - want).max() <= 1e-9 * np.abs(want).max(), (name, got, want)


F_EXT_HZ = 4000.0         # the reference's extended modal basis


def _truncation_bound(ext, o, i, omega, zeta, quantity):
    """|exact - state-space| of the modes between the FMU's cut-off and ``F_EXT_HZ``.

    For a truncated mode s the state space keeps only its static part 1/w_s^2, in D
    (displacement rows) or not at all (velocity and acceleration rows); the exact modal
    term is T_s = 1/(w_s^2 - w^2 + 2 i zeta w_s w).  Summed with absolute values: an
    upper bound of what the truncation changes in channel (o, i), plus the quasi-static
    residual above ``F_EXT_HZ`` that velocity and acceleration rows lack.
    """
    w_s = ext.omega
    cut = w_s > TWO_PI * FMAX_HZ * (1 + 1e-12)
    T = 1.0 / (w_s ** 2 - omega ** 2 + 2j * zeta * w_s * omega)
    d = {"displacement": T - 1.0 / w_s ** 2, "velocity": 1j * omega * T,
         "acceleration": -omega ** 2 * T}[quantity]
    bound = float(np.sum(np.abs(ext.Phi_out[o, cut] * ext.Phi_in[cut, i] * d[cut])))
    # above F_EXT_HZ the reference has the quasi-static residual R in every quantity
    # (i w R, -w^2 R); the state space has it in displacement rows only
    if quantity != "displacement" and ext.residual is not None:
        bound += omega ** (1 if quantity == "velocity" else 2) * abs(ext.residual[o, i])
    return bound


_EXT = {}


def _extended_basis():
    """Modal basis of the bundled model up to F_EXT_HZ (all inputs and outputs)."""
    from mstmm.response import modal_basis
    if "b" not in _EXT:
        _EXT["b"] = modal_basis(ufcmt_system(), fmax_hz=F_EXT_HZ)
    return _EXT["b"]


@pytest.mark.parametrize("inp, f_hz", [("Fz", 35.0), ("Fz", 150.0), ("Fz", 420.0),
                                        ("Fx", 760.0), ("ag_z", 60.0), ("ag_x", 240.0)])
def test_steady_state_sine_matches_the_mstmm_frf(ufcmt_dir, inp, f_hz):
    """Steady-state response of the FMU to a sine = the MSTMM FRF (as ``ufcmt frf``).

    Reference: modal superposition over all modes up to 4 kHz plus the exact static
    residual of the rest in every quantity (``frf_modal(residual_on="all")``, what
    ``ufcmt frf`` computes for a model that declares modal damping).  The FMU keeps the
    modes up to 2 kHz; the difference allowed is the computed truncation bound (modes
    between 2 and 4 kHz, and the quasi-static residual above 4 kHz that velocity and
    acceleration rows lack) plus the computed effect of the zero-order hold at the
    sampling step.  zeta = 0.2 in both so that the transient (slowest mode 7.45 Hz: time
    constant 0.11 s) dies within the 1.2 s run.
    """
    import dataclasses
    from mstmm.response import frf_modal
    zeta, h, T = 0.2, 2e-5, 1.2
    sys0 = ufcmt_system()
    system = sys0.replace(modal_damping=zeta)
    ext = _extended_basis()
    ext_z = dataclasses.replace(ext, zeta=ext.zeta - sys0.modal_damping + zeta)
    H = frf_modal(system, [f_hz], basis=ext_z, residual_on="all")
    outs = ["tip_rel_x", "tip_rel_y", "tip_rel_z", "tip_acc_x", "tip_acc_y", "tip_acc_z"]
    i = H.inputs.index(inp)
    oi = [H.outputs.index(o) for o in outs]
    Href = H.values[0, oi, i]

    s = Slave(ufcmt_dir, f"sine_{inp}_{f_hz:g}", start_values={"zeta": zeta}).init()
    n = int(round(T / h))
    tk = np.arange(n) * h
    u = np.zeros((n, len(s.inputs)))
    u[:, s.inputs.index(inp)] = np.sin(TWO_PI * f_hz * tk)
    # outputs read after setting the input of t_k: y[k] = C x[k] + D u[k]
    y = np.empty((n, len(outs)))
    ovr = [s.vr[o] for o in outs]
    for k in range(n):
        s.fmu.setReal(s.in_vr, list(u[k]))
        y[k] = s.fmu.getReal(ovr)
        s.fmu.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
    s.free()
    w = TWO_PI * f_hz
    sel = tk >= T - 0.25                         # least squares: y = Re(Y e^{i w t})
    X = np.column_stack([np.cos(w * tk[sel]), -np.sin(w * tk[sel])])
    coef, *_ = np.linalg.lstsq(X, y[sel], rcond=None)
    Y = (coef[0] + 1j * coef[1]) / -1j          # per unit input: sin(w t) = Re(-i e^{i w t})
    # (a) the FMU is the exact ZOH discretisation of the library's state space: its
    # steady state is G(z) = C (z I - Ad)^-1 Bd + D at z = e^{i w h}, to 1e-5 of the
    # response (least-squares fit over 0.25 s; transient decayed to ~e^-9)
    from mstmm.response import modal_state_space
    from mstmm.simulate import discretize_zoh
    ss = modal_state_space(system, basis=dataclasses.replace(
        library_basis(), zeta=library_basis().zeta - sys0.modal_damping + zeta))
    rows = [ss.outputs.index(o) for o in outs]
    col = ss.inputs.index(inp)
    Ad, Bd = discretize_zoh(ss.A, ss.B, h)
    z = np.exp(1j * w * h)
    n_x = ss.A.shape[0]
    G = ss.C[rows] @ np.linalg.solve(z * np.eye(n_x) - Ad, Bd[:, col]) + ss.D[rows, col]
    Hss = ss.C[rows] @ np.linalg.solve(1j * w * np.eye(n_x) - ss.A, ss.B[:, col]) \
        + ss.D[rows, col]
    for k, o in enumerate(outs):
        quantity = "displacement" if o.startswith("tip_rel") else "acceleration"
        bound = _truncation_bound(ext, oi[k], i, w, zeta, quantity)
        same_kind = np.abs(Href[[j for j in range(len(outs)) if outs[j][:7] == o[:7]]]).max()
        if abs(Href[k]) < 1e-6 * same_kind:
            continue                            # a channel that is zero by symmetry
        scale = abs(Href[k])
        assert abs(Y[k] - G[k]) <= 1e-5 * scale, (o, Y[k], G[k])
        # (b) continuous state space vs the MSTMM FRF: within the truncation bound
        # (+1e-6 of the response: round-off of the static residual H0 - sum phi phi/w^2,
        # whose terms cancel strongly for base excitation)
        assert abs(Hss[k] - Href[k]) <= bound * (1 + 1e-6) + 1e-6 * scale, \
            (o, Hss[k], Href[k], bound)
        # (c) hence the FMU vs the FRF seen through the hold (a held sine reaches the
        # structure with the gain e^{-i w h/2} sinc(w h/2); the feedthrough D u[k] sees
        # the samples): within the truncation bound plus the remaining, second-order,
        # sampling effect |G - Hss_zoh| that (a) pins down
        D = ss.D[rows[k], col]
        zoh = np.exp(-0.5j * w * h) * np.sinc(w * h / TWO_PI)
        ref_zoh = (Href[k] - D) * zoh + D
        sampling = abs(G[k] - ((Hss[k] - D) * zoh + D))
        err = abs(Y[k] - ref_zoh)
        print(f"{inp} {f_hz:g} Hz {o}: |H| {scale:.4g}, |FMU - FRF| {err:.3g} "
              f"({err / scale:.2e}), truncation bound {bound:.3g}, sampling {sampling:.2g}")
        assert err <= bound * (1 + 1e-6) + sampling + 2e-5 * scale


_LIB = {}


def library_basis():
    """The library's modal basis up to the FMU's cut-off (independent solve)."""
    from mstmm.response import modal_basis
    if "b" not in _LIB:
        _LIB["b"] = modal_basis(ufcmt_system(), fmax_hz=FMAX_HZ)
    return _LIB["b"]


def test_stiffer_tool_holder_resolves_inside_the_fmu(ufcmt_dir, tmp_path, capsys):
    # waviness paper sec. 5: hinge 30 z stiffness 9.5e7 -> 1.2e8 N/m.  The FMU re-solves
    # at initialisation; its calculated f_mode_N must equal `ufcmt modes` on a model
    # file with that stiffness (same MSTMM search, root tolerance 1e-12: compare 1e-9).
    from mstmm.cli import main
    from mstmm.modelfile import dump_model
    from mstmm.parameters import set_parameter
    s = Slave(ufcmt_dir, "stiff", start_values={"hinge30.k_z": 1.2e8}).init()
    n = s.fmu.getInteger([s.vr["n_modes"]])[0]
    f_fmu = np.array(s.real(*[f"f_mode_{i + 1}" for i in range(n)]))
    assert s.real("hinge30.k_z")[0] == 1.2e8
    s.free()
    path = dump_model(set_parameter(ufcmt_system(), "30.k_z", 1.2e8), tmp_path / "stiff.toml")
    assert main(["modes", "--model", str(path), "--fmax", str(FMAX_HZ), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    f_cli = np.array([m["frequency_hz"] for m in doc["modes"]])
    assert f_fmu.shape == f_cli.shape
    np.testing.assert_allclose(f_fmu, f_cli, rtol=1e-9)
    # and the change is real: the holder mode (Table 3 mode 17, 978 Hz at 9.5e7) moved up
    s0 = Slave(ufcmt_dir, "default").init()
    f0 = np.array(s0.real(*[f"f_mode_{i + 1}" for i in range(n)]))
    s0.free()
    k = holder_mode() - 1
    assert f_fmu[k] > f0[k] * 1.05


_DIRECT_CASES = [("Fz", f) for f in (35.0, 150.0, 420.0, 760.0)] + \
    [("Fx", f) for f in (150.0, 760.0)] + [("ag_x", f) for f in (35.0, 130.0, 420.0)] + \
    [("ag_z", f) for f in (35.0, 130.0, 420.0, 760.0)]
# ag_z at 420 and 760 Hz was a strict xfail until the mode shapes came from the sparse
# characteristic matrix (mstmm.expanded): the shapes from the condensed U_bar carried
# an error of 1.3e-3 (420 Hz) to 9e-2 (760 Hz) in the small difference of the tool-tip
# and workpiece motions (both ~ -a/w^2 relative to the ground), now 1.5e-7.


@pytest.mark.parametrize("inp, f_hz", _DIRECT_CASES)
def test_state_space_matches_the_direct_frf(inp, f_hz):
    """The FMU's model against the direct transfer-matrix FRF (no modal superposition).

    The FMU steps the continuous state space exactly (tests above: to 1e-9 in time, to
    1e-5 in steady state); here that state space, undamped, is compared with
    ``frf_direct`` of the undamped model (the direct route knows only physical damping)
    at frequencies away from resonances.  Allowed: the computed truncation bound of the
    modes between 2 and 4 kHz (zeta = 0), an estimate for the modes above 4 kHz (3x
    their quasi-static residual times w^2/(w_ext^2 - w^2)), for ground inputs 1e-8 of
    the ground displacement 1/w^2 that the relative output is a difference within, and
    1e-6 of the response (round-off of the static residual).
    """
    import dataclasses
    from mstmm.response import frf_direct, modal_state_space
    sys0 = ufcmt_system()
    undamped = sys0.replace(modal_damping=0.0)
    outs = ["tip_rel_x", "tip_rel_y", "tip_rel_z"]
    Hd = frf_direct(undamped, [f_hz], [inp], outs).values[0, :, 0]
    lib = library_basis()
    ss = modal_state_space(undamped, basis=dataclasses.replace(
        lib, zeta=lib.zeta - sys0.modal_damping))
    w = TWO_PI * f_hz
    rows = [ss.outputs.index(o) for o in outs]
    col = ss.inputs.index(inp)
    n_x = ss.A.shape[0]
    Hss = ss.C[rows] @ np.linalg.solve(1j * w * np.eye(n_x) - ss.A, ss.B[:, col]) \
        + ss.D[rows, col]
    ext = _extended_basis()
    for k, o in enumerate(outs):
        if abs(Hd[k]) < 1e-6 * np.abs(Hd).max():
            continue                             # zero by symmetry
        bound = _truncation_bound(ext, ext.outputs.index(o), ext.inputs.index(inp), w,
                                  0.0, "displacement")
        # modes above 4 kHz: their dynamic part w^2/(w_s^2 (w_s^2 - w^2)) is at most
        # w^2/(w_ext^2 - w^2) of their static flexibility, estimated by the residual R
        w_ext = TWO_PI * F_EXT_HZ
        rest = 3.0 * w ** 2 / (w_ext ** 2 - w ** 2) * abs(
            ext.residual[ext.outputs.index(o), ext.inputs.index(inp)])
        # a ground input: the relative output is the small difference of two motions of
        # the size of the ground displacement 1/w^2; mode-shape precision 1e-8 of it
        common = 1e-8 / w ** 2 if inp.startswith("ag_") else 0.0
        err = abs(Hss[k] - Hd[k])
        print(f"{inp} {f_hz:g} Hz {o}: |H| {abs(Hd[k]):.4g}, |SS - direct| "
              f"{err / abs(Hd[k]):.2e} rel, bound {bound / abs(Hd[k]):.2e} + "
              f"{rest / abs(Hd[k]):.1e} (> 4 kHz) + {common / abs(Hd[k]):.1e} (common mode)")
        assert err <= bound * (1 + 1e-6) + rest + common + 1e-6 * abs(Hd[k]), \
            (o, Hss[k], Hd[k], bound)
