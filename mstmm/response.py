"""Forced response: frequency response functions and the modal state-space model.

Two independent routes (they must agree):

(a) **direct** -- the inhomogeneous overall transfer equation ``U_bar z = -u`` solved at
    every frequency with complex transfer matrices (hinge dampers, Rayleigh beta);
(b) **modal superposition** (waviness paper eq. 24-27) over the mass-normalised
    augmented eigenvectors with modal damping
    ``zeta_s = zeta_0 + beta omega_s / 2 + C_s / (2 omega_s M_s)``, plus the static
    residual of the truncated modes computed exactly by the direct route at omega = 0.

A base acceleration ``a_g d`` is treated in coordinates relative to the ground: the
structure carries the inertia load ``-M iota a_g`` (``iota`` the rigid translation along
``d``) with the ground held still; absolute motion adds the ground's own motion.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from mstmm._blas import single_threaded

from mstmm.assembly import Assembler, beam_segments_for, input_load
from mstmm.elements import RigidBody, skew
from mstmm.modes import _gauss, mode_shapes
from mstmm.transfer import beam_states_along

TWO_PI = 2 * np.pi

#: SI unit of each input kind and output quantity (the model file's units).
INPUT_UNITS = {"force": "N", "moment": "N m", "base_acceleration": "m/s^2"}
OUTPUT_UNITS = {"displacement": "m", "velocity": "m/s", "acceleration": "m/s^2"}


def channel_unit(channel) -> str:
    """SI unit of an :class:`~mstmm.system.Input` or :class:`~mstmm.system.Output`."""
    if hasattr(channel, "quantity"):
        return OUTPUT_UNITS[channel.quantity]
    return INPUT_UNITS[channel.kind]


def frf_unit(inp, out) -> str:
    """Unit of ``H = output / input``, e.g. ``m/N``, ``(m/s^2)/N``, ``m/(N m)``.

    Parameters
    ----------
    inp : Input
    out : Output
    """
    def group(u):
        return f"({u})" if ("/" in u or " " in u) else u
    return f"{group(channel_unit(out))}/{group(channel_unit(inp))}"


@dataclass
class FRFResult:
    """Frequency response matrix.

    Attributes
    ----------
    frequency_hz : ndarray, shape (n_freq,)
    values : ndarray, shape (n_freq, n_out, n_in), complex
        Output per unit input (m/N, (m/s^2)/(m/s^2), ...; :func:`frf_unit`).
    outputs, inputs : list of str
    method : str
    """

    frequency_hz: np.ndarray
    values: np.ndarray
    outputs: list
    inputs: list
    method: str
    info: dict = field(default_factory=dict)

    def channel(self, output: str, input: str) -> np.ndarray:
        """``H(f)`` of one output/input pair, shape (n_freq,)."""
        return self.values[:, self.outputs.index(output), self.inputs.index(input)]

    def plot(self, output=None, input=None, ax=None):
        """Bode magnitude plot (matplotlib) of one channel (default: the first)."""
        import matplotlib.pyplot as plt
        output = output or self.outputs[0]
        input = input or self.inputs[0]
        if ax is None:
            _, ax = plt.subplots()
        ax.semilogy(self.frequency_hz, np.abs(self.channel(output, input)),
                    label=f"{output} / {input} ({self.method})")
        ax.set_xlabel("frequency [Hz]")
        ax.set_ylabel("|H|")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
        return ax


def _resolve(system, inputs, outputs):
    ins = [system.input(i) if isinstance(i, str) else i for i in (inputs or system.inputs)]
    outs = [system.output(o) if isinstance(o, str) else o
            for o in (outputs or system.outputs)]
    if not ins or not outs:
        raise ValueError(f"model {system.name!r} needs at least one input and one output")
    return ins, outs


def _point_rows(system, name, states_of, omega, loads=()):
    """Motion [r, theta] (nf, 6, k) of named point ``name`` from kept input states.

    ``loads`` are the load columns (one per column of the states), needed for points
    inside a beam that carries a distributed load.
    """
    p = system.point(name)
    el = system.element(p.body)
    oe = system.topology.elements[p.body]
    Z = states_of(p.body)                     # (nf, 12, k)
    if isinstance(el, RigidBody):
        p1 = np.asarray(oe.inputs[0].at)
        r = Z[:, 0:3] - skew(p.at - p1) @ Z[:, 3:6]
        return np.concatenate([r, Z[:, 3:6]], axis=1)
    s = system.beam_coordinate(el, p.at)
    s_in = el.length - s if oe.beam_reversed else s
    dist = np.array([ld.beam.get(p.body, np.zeros(3)) for ld in loads]) if loads else None
    out = np.empty((Z.shape[0], 6, Z.shape[2]), dtype=Z.dtype)
    for i, w in enumerate(omega):
        out[i] = beam_states_along(el, w, oe.beam_reversed, [s_in], Z[i],
                                   damped=np.iscomplexobj(Z),
                                   beta=system.stiffness_proportional, loads=dist)[0, :6]
    return out


def _quantity_factor(q, omega):
    iw = 1j * omega
    return {"displacement": np.ones_like(iw), "velocity": iw, "acceleration": iw ** 2}[q]


def _ground_term(inp, out, omega):
    """Absolute-motion correction of a base-acceleration input (unit ground accel.).

    The ground's own motion along the output direction per unit ground acceleration:
    ``proj / (i omega)^2``, ``proj / (i omega)`` and ``proj`` for a displacement, velocity
    and acceleration output (``proj = d_input . d_output``).  Each is written without
    dividing by ``omega`` where it need not be, so that at ``omega = 0`` the acceleration
    term is its value ``proj`` (the limit; ``x_g (i omega)^2`` gave ``inf * 0 = NaN``),
    and the unbounded ground displacement and velocity under a constant acceleration
    are ``-inf`` and ``-i inf`` (times the sign of ``proj``), never NaN.
    """
    if inp.kind != "base_acceleration" or out.relative_to is not None:
        return 0.0
    proj = float(inp.direction @ out.direction)
    if proj == 0.0:
        return 0.0
    omega = np.asarray(omega, dtype=float)
    term = np.zeros(omega.shape, dtype=complex)
    with np.errstate(divide="ignore"):
        if out.quantity == "acceleration":
            term.real = proj
        elif out.quantity == "velocity":
            term.imag = -proj / omega          # proj / (i omega)
        else:
            term.real = -proj / omega ** 2     # proj / (i omega)^2
    return term


def _relative_displacement(system, outs, motion):
    """Project point motions onto output directions, relative where asked."""
    cols = []
    for o in outs:
        m = motion(o.point)[:, 0:3]
        if o.relative_to is not None:
            m = m - motion(o.relative_to)[:, 0:3]
        cols.append(np.einsum("j,njk->nk", o.direction, m))
    return np.stack(cols, axis=1)                # (nf, n_out, n_in)


@single_threaded
def frf_direct(system, frequency_hz, inputs=None, outputs=None, *,
               chunk: int = 128) -> FRFResult:
    """FRF from the inhomogeneous transfer equation (route (a)).

    The damping is the physical one only: hinge dampers ``c``, ``cr`` and the Rayleigh
    ``stiffness_proportional`` beta.  A model's ``modal_damping`` ratio exists only in
    modal superposition (:func:`frf_modal`) and is not used here.

    Parameters
    ----------
    frequency_hz : array_like, shape (n_freq,)  [Hz]
    inputs, outputs : sequence of str, optional
        Channel names (default: all of the model's).
    """
    ins, outs = _resolve(system, inputs, outputs)
    f = np.atleast_1d(np.asarray(frequency_hz, dtype=float))
    omega = TWO_PI * f
    asm = Assembler(system, segments=beam_segments_for(system, omega.max()))
    loads = [input_load(system, i) for i in ins]
    keep = {system.point(o.point).body for o in outs}
    keep |= {system.point(o.relative_to).body for o in outs if o.relative_to}
    H = np.empty((f.size, len(outs), len(ins)), dtype=complex)
    for a in range(0, f.size, chunk):
        w = omega[a:a + chunk]
        ev = asm.evaluate(w, loads=loads, keep=keep, damped=True)
        try:
            z = np.linalg.solve(ev.U, -ev.u)             # (nf, n, n_in)
        except np.linalg.LinAlgError:
            raise ValueError("the system matrix is singular at a requested frequency "
                             "(an undamped natural frequency or omega = 0 of a free "
                             "system)") from None
        zz = np.concatenate([z, np.broadcast_to(np.eye(len(ins)), (w.size,) + (len(ins),) * 2)],
                            axis=1)

        def states_of(eid, ev=ev, zz=zz):
            return ev.inputs[eid][0] @ zz

        cache = {}

        def motion(name, w=w, states_of=states_of):
            if name not in cache:
                cache[name] = _point_rows(system, name, states_of, w, loads)
            return cache[name]
        X = _relative_displacement(system, outs, motion)
        for oi, o in enumerate(outs):
            fac = _quantity_factor(o.quantity, w)
            for ii, i in enumerate(ins):
                H[a:a + chunk, oi, ii] = X[:, oi, ii] * fac + _ground_term(i, o, w)
    return FRFResult(f, H, [o.name for o in outs], [i.name for i in ins], "direct")


# ---------------------------------------------------------------------- modal route
@dataclass
class ModalBasis:
    """Mass-normalised modes with their participation in given inputs and outputs.

    Attributes
    ----------
    omega : ndarray, shape (m,)  [rad/s]
    zeta : ndarray, shape (m,)
    Phi_in : ndarray, shape (m, n_in)
        Modal forces per unit input, ``f_s = <f, V^s>`` (eq. 26).
    Phi_out : ndarray, shape (n_out, m)
        Output displacement (relative coordinates) per unit modal coordinate.
    residual : ndarray, shape (n_out, n_in) or None
        Static flexibility of the truncated modes [output per input].
    """

    omega: np.ndarray
    zeta: np.ndarray
    Phi_in: np.ndarray
    Phi_out: np.ndarray
    residual: Optional[np.ndarray]
    inputs: list
    outputs: list
    shapes: list


def _translation_coords(system, d, quad_omega):
    out = {}
    for b in system.bodies:
        if isinstance(b, RigidBody):
            if b.mass > 0:
                out[b.id] = np.concatenate([np.sqrt(b.mass) * d, np.zeros(3)])
        elif b.rho > 0:
            s, w = _gauss(b, quad_omega)
            out[b.id] = np.concatenate([(np.sqrt(w * b.rho * b.A)[:, None] * d).ravel(),
                                        np.zeros(s.size)])
    return out


@single_threaded
def modal_basis(system, inputs=None, outputs=None, *, fmax_hz: Optional[float] = None,
                n_modes: Optional[int] = None, residual: bool = True, modal=None,
                shapes=None) -> ModalBasis:
    """Modes, modal damping and participation factors for modal superposition.

    Parameters
    ----------
    fmax_hz : float, optional
        Keep the modes up to this frequency (default: those of ``modal``).
    n_modes : int, optional
        Keep the lowest ``n_modes``.
    residual : bool
        Compute the static residual of the truncated modes (grounded systems only).
    modal : ModalResult, optional
        Reuse an eigen solution; otherwise one is computed up to ``fmax_hz``.
    """
    from mstmm.eigen import natural_frequencies
    ins, outs = _resolve(system, inputs, outputs)
    if modal is None:
        if fmax_hz is None:
            raise ValueError("give fmax_hz or a ModalResult")
        modal = natural_frequencies(system, fmax_hz)
    shapes = shapes if shapes is not None else mode_shapes(modal)
    if fmax_hz is not None:
        shapes = [s for s in shapes if s.frequency_hz <= fmax_hz * (1 + 1e-12)]
    if n_modes is not None:
        shapes = shapes[:n_modes]
    m = len(shapes)
    omega = np.array([s.omega for s in shapes])
    beta = system.stiffness_proportional
    zeta = np.array([system.modal_damping + beta * s.omega / 2
                     + s.modal_damping_coefficient / (2 * s.omega * s.modal_mass)
                     for s in shapes])
    Phi_in = np.zeros((m, len(ins)))
    for k, sh in enumerate(shapes):
        for j, inp in enumerate(ins):
            if inp.kind == "force":
                Phi_in[k, j] = inp.direction @ sh.point_motion(inp.point)[0:3]
            elif inp.kind == "moment":
                Phi_in[k, j] = inp.direction @ sh.point_motion(inp.point)[3:6]
            else:
                iota = _translation_coords(system, inp.direction, sh.omega)
                mc = sh.mass_coordinates
                Phi_in[k, j] = -sum(mc[e] @ iota[e] for e in mc)
    Phi_out = np.zeros((len(outs), m))
    for k, sh in enumerate(shapes):
        for i, o in enumerate(outs):
            r = sh.point_motion(o.point)[0:3]
            if o.relative_to is not None:
                r = r - sh.point_motion(o.relative_to)[0:3]
            Phi_out[i, k] = o.direction @ r
    res = None
    if residual and system.topology.boundaries[0].kind == "root_fixed":
        static_outs = [type(o)(o.name, o.point, o.direction, "displacement", o.relative_to)
                       for o in outs]
        # exact static flexibility (relative coordinates: no ground term at omega = 0)
        H0 = _static(system, ins, static_outs)
        res = H0 - (Phi_out / omega ** 2) @ Phi_in if m else H0
    return ModalBasis(omega, zeta, Phi_in, Phi_out, res, [i.name for i in ins],
                      [o.name for o in outs], shapes)


def _static(system, ins, outs) -> np.ndarray:
    asm = Assembler(system)
    loads = [input_load(system, i) for i in ins]
    keep = {system.point(o.point).body for o in outs}
    keep |= {system.point(o.relative_to).body for o in outs if o.relative_to}
    ev = asm.evaluate(np.zeros(1), loads=loads, keep=keep)
    z = np.linalg.solve(ev.U, -ev.u)
    zz = np.concatenate([z, np.eye(len(ins))[None]], axis=1)
    X = _relative_displacement(
        system, outs, lambda name: _point_rows(system, name,
                                               lambda e: ev.inputs[e][0] @ zz, np.zeros(1),
                                               loads))
    return X[0].real


def frf_modal(system, frequency_hz, inputs=None, outputs=None, *, basis=None,
              residual_on: str = "all", **basis_kw) -> FRFResult:
    """FRF by modal superposition (route (b), eq. 24-27) with the static residual.

    Parameters
    ----------
    residual_on : {"all", "displacement"}
        ``"all"`` (default, the accurate choice): the residual flexibility of the
        truncated modes moves quasi-statically, so it enters displacement, velocity
        (``i omega R``) and acceleration (``-omega^2 R``) outputs.  ``"displacement"``:
        only displacement outputs get it -- exactly what :class:`ModalStateSpace`
        represents (a feedthrough ``D`` cannot carry ``i omega R``).
    """
    if residual_on not in ("all", "displacement"):
        raise ValueError(f"residual_on must be 'all' or 'displacement', got {residual_on!r}")
    ins, outs = _resolve(system, inputs, outputs)
    basis = basis or modal_basis(system, ins, outs, **basis_kw)
    f = np.atleast_1d(np.asarray(frequency_hz, dtype=float))
    w = TWO_PI * f
    den = (basis.omega ** 2)[None] - (w ** 2)[:, None] + \
        2j * (basis.zeta * basis.omega)[None] * w[:, None]        # (nf, m)
    X = np.einsum("ik,nk,kj->nij", basis.Phi_out, 1.0 / den, basis.Phi_in)
    H = np.empty_like(X)
    for oi, o in enumerate(outs):
        fac = _quantity_factor(o.quantity, w)
        res = 0.0
        if basis.residual is not None and (residual_on == "all"
                                           or o.quantity == "displacement"):
            res = basis.residual[oi][None, :]
        for ii, i in enumerate(ins):
            H[:, oi, ii] = (X[:, oi, ii] + (res[:, ii] if np.ndim(res) else 0.0)) * fac \
                + _ground_term(i, o, w)
    return FRFResult(f, H, [o.name for o in outs], [i.name for i in ins], "modal",
                     {"n_modes": len(basis.omega), "residual": basis.residual is not None})


@dataclass
class ModalStateSpace:
    """``x' = A x + B u``, ``y = C x + D u`` with ``x = [q; q']`` (unit modal masses).

    Outputs follow each channel's quantity: displacement rows ``[Phi, 0]`` (+ static
    residual in ``D``; velocity and acceleration rows carry no residual, so this model
    equals ``frf_modal(..., residual_on="displacement")``), velocity ``[0, Phi]``,
    acceleration
    ``[-Phi Omega^2, -Phi 2 Z Omega]`` with ``D = Phi Phi_in`` (+ the ground's own
    acceleration for absolute outputs of a base-acceleration input).  Absolute
    displacement or velocity outputs of a base-acceleration input append the ground's
    velocity and displacement as states (``v_g' = a_g``, ``x_g' = v_g``).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    inputs: list
    outputs: list
    omega: np.ndarray
    zeta: np.ndarray

    def frf(self, frequency_hz) -> np.ndarray:
        """``C (i omega - A)^-1 B + D``, shape (n_freq, n_out, n_in)."""
        w = TWO_PI * np.atleast_1d(frequency_hz)
        n = self.A.shape[0]
        out = np.empty((w.size, self.C.shape[0], self.B.shape[1]), dtype=complex)
        for k, wk in enumerate(w):
            out[k] = self.C @ np.linalg.solve(1j * wk * np.eye(n) - self.A, self.B) + self.D
        return out


def modal_state_space(system, inputs=None, outputs=None, *, basis=None,
                      **basis_kw) -> ModalStateSpace:
    """Modal state-space model (A, B, C, D) for chosen inputs, outputs and modes."""
    ins, outs = _resolve(system, inputs, outputs)
    basis = basis or modal_basis(system, ins, outs, **basis_kw)
    m = basis.omega.size
    Om2 = np.diag(basis.omega ** 2)
    Z2 = np.diag(2 * basis.zeta * basis.omega)
    # ground velocity and displacement of base inputs, needed by absolute disp./vel. outputs
    base = [j for j, i in enumerate(ins) if i.kind == "base_acceleration"]
    need_ground = any(o.relative_to is None and o.quantity != "acceleration" for o in outs)
    g = base if need_ground else []
    ng = len(g)
    n = 2 * m + 2 * ng
    A = np.zeros((n, n))
    A[:m, m:2 * m] = np.eye(m)
    A[m:2 * m, :m] = -Om2
    A[m:2 * m, m:2 * m] = -Z2
    B = np.zeros((n, len(ins)))
    B[m:2 * m] = basis.Phi_in
    for k, j in enumerate(g):
        B[2 * m + k, j] = 1.0                       # v_g' = a_g
        A[2 * m + ng + k, 2 * m + k] = 1.0          # x_g' = v_g
    C = np.zeros((len(outs), n))
    D = np.zeros((len(outs), len(ins)))
    for i, o in enumerate(outs):
        phi = basis.Phi_out[i]
        if o.quantity == "displacement":
            C[i, :m] = phi
            if basis.residual is not None:
                D[i] = basis.residual[i]
        elif o.quantity == "velocity":
            C[i, m:2 * m] = phi
        else:
            C[i, :m] = -phi @ Om2
            C[i, m:2 * m] = -phi @ Z2
            D[i] = phi @ basis.Phi_in
        if o.relative_to is not None:
            continue
        for k, j in enumerate(base):
            proj = float(ins[j].direction @ o.direction)
            if o.quantity == "acceleration":
                D[i, j] += proj
            else:
                kk = g.index(j)
                col = 2 * m + kk if o.quantity == "velocity" else 2 * m + ng + kk
                C[i, col] += proj
    return ModalStateSpace(A, B, C, D, basis.inputs, basis.outputs, basis.omega, basis.zeta)
