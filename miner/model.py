"""Symbolic derivation of the 7-DOF mobile-miner model and its generated numerical code.

The model is the one of the thesis's appendix (section 10.1): four rigid bodies, the rear
part ``m1`` (translation ``z`` along N.z), the front part ``m4`` (swing ``thetap`` about
A.y and translation ``zp`` along P.z), the boom ``m2`` (out-of-plane tilt ``e`` about P.x,
swing ``theta`` about D.y, twist ``tw`` about B.z) and the cutter wheel ``m3`` (rotation
``phi`` about T.y).  Frames and points follow the appendix exactly::

    A = N;  P = A rot(thetap, A.y);  D = P rot(e, P.x);  B = D rot(theta, D.y)
    T = B rot(tw, B.z);  C = T rot(phi, T.y)
    O1 = O + z N.z;  O4 = O1 + zp P.z;  O2 = O4 - L2 B.z;  O3 = O2 - L3 B.z

Gravity acts along -N.y (potential ``m g y``).  The equations of motion come from
``sympy.physics.mechanics.LagrangesMethod`` (eq. 4-7 of the thesis); the mass matrix, the
forcing vector, the kinematics the cutter loads need and the linearisation (eq. 8-10) are
turned into numpy code by :func:`_codegen` after common-subexpression elimination
(``sympy.cse``).  The code works on a *batch* of states/parameters (leading axis), so a
whole parameter study can be integrated at once.

References
----------
"Mobile miner load model", master thesis, KTH, TRITA SCI-GRU 2020:272, section 6.4-6.6,
eq. (4)-(10) and appendix 10.1.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.util
import logging
import os
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

log = logging.getLogger(__name__)

#: generalised coordinates, in the thesis's order (appendix: ``q = [z, e, theta, zp,
#: thetap, tw, phi]``)
Q_NAMES = ("z", "e", "theta", "zp", "thetap", "tw", "phi")
#: readable names of the coordinates
Q_LABELS = {
    "z": "rear-part translation (z)",
    "e": "boom out-of-plane tilt (e)",
    "theta": "boom swing (theta)",
    "zp": "front-part translation (zp)",
    "thetap": "front-part swing (thetap)",
    "tw": "boom twist (tw)",
    "phi": "cutter-wheel rotation (phi)",
}
#: physical parameters, in the order of the parameter vector ``p``
P_NAMES = ("m1", "m2", "m3", "m4",
           "I40", "I44", "I41", "I11", "I2", "I12", "I30", "I3",
           "L2", "L3", "g",
           "k1", "k2", "ke", "kt", "k4", "k4p",
           "c1", "c2", "ce", "ctw", "c4p", "cthp",
           "z0", "e0", "theta0", "zp0", "thetap0", "tw0")
#: external loads: force at O3 and moment on the wheel (N frame), motor torque
LOAD_NAMES = ("Fx", "Fy", "Fz", "Mx", "My", "Mz", "Me")


def _derive():
    """Build the Lagrangian system with sympy; return the symbolic pieces."""
    import sympy as sp
    from sympy.physics.mechanics import (LagrangesMethod, Lagrangian, Point,
                                         ReferenceFrame, RigidBody, dynamicsymbols,
                                         inertia)
    q = dynamicsymbols(" ".join(Q_NAMES))
    z, e, th, zp, thp, tw, phi = q
    qd = [qi.diff() for qi in q]
    zd, ed, thd, zpd, thpd, twd, phid = qd
    p = sp.symbols(" ".join(P_NAMES))
    P = dict(zip(P_NAMES, p))
    Ls = sp.symbols(" ".join(LOAD_NAMES))
    Fx, Fy, Fz, Mx, My, Mz, Me = Ls

    N = ReferenceFrame("N")
    A = N.orientnew("A", "Axis", [0, N.x])
    Pf = A.orientnew("P", "Axis", [thp, A.y])
    D = Pf.orientnew("D", "Axis", [e, Pf.x])
    B = D.orientnew("B", "Axis", [th, D.y])
    T = B.orientnew("T", "Axis", [tw, B.z])
    C = T.orientnew("C", "Axis", [phi, T.y])

    O = Point("O")
    O.set_vel(N, 0)
    O1 = O.locatenew("O1", z * N.z)
    O1.set_vel(N, zd * N.z)
    O4 = O1.locatenew("O4", zp * Pf.z)
    O4.set_vel(Pf, zpd * Pf.z)
    O4.v1pt_theory(O1, N, Pf)
    O2 = O4.locatenew("O2", -P["L2"] * B.z)
    O2.v2pt_theory(O4, N, B)
    O3 = O2.locatenew("O3", -P["L3"] * B.z)
    O3.v2pt_theory(O2, N, B)

    # m1's frame A does not rotate: its inertia never enters (appendix: I8, I9, I10)
    body1 = RigidBody("mass1", O1, A, P["m1"], (inertia(A, 0, 0, 0), O1))
    body4 = RigidBody("mass4", O4, Pf, P["m4"], (inertia(Pf, P["I40"], P["I44"], P["I41"]), O4))
    body2 = RigidBody("mass2", O2, T, P["m2"], (inertia(T, P["I11"], P["I2"], P["I12"]), O2))
    # axisymmetric wheel: I30 about both diameters, I3 about its axis C.y
    body3 = RigidBody("mass3", O3, C, P["m3"], (inertia(C, P["I30"], P["I3"], P["I30"]), O3))

    g = P["g"]
    V = (sp.Rational(1, 2) * P["k1"] * (z - P["z0"]) ** 2
         + sp.Rational(1, 2) * P["k4p"] * (thp - P["thetap0"]) ** 2
         + sp.Rational(1, 2) * P["k2"] * (th - P["theta0"]) ** 2
         + sp.Rational(1, 2) * P["ke"] * (e - P["e0"]) ** 2
         + sp.Rational(1, 2) * P["kt"] * (tw - P["tw0"]) ** 2
         + sp.Rational(1, 2) * P["k4"] * (zp - P["zp0"]) ** 2
         + P["m2"] * g * O2.pos_from(O).dot(N.y)
         + P["m3"] * g * O3.pos_from(O).dot(N.y)
         + P["m4"] * g * O4.pos_from(O).dot(N.y))
    for b in (body1, body2, body3, body4):
        b.potential_energy = 0
    La = Lagrangian(N, body1, body2, body3, body4) - V

    # generalised (non-conservative) forces, as in the appendix's force list
    Cz, Ce, Cz4 = -P["c1"] * zd, -P["ce"] * ed, -P["c4p"] * zpd
    Cth, Cthp, Ctw = -P["c2"] * thd, -P["cthp"] * thpd, -P["ctw"] * twd
    fl = [(C, Mx * N.x + My * N.y + Mz * N.z), (O3, Fx * N.x + Fy * N.y + Fz * N.z),
          (C, Me * C.y), (T, -Me * T.y),
          (T, Ctw * T.z), (B, -Ctw * B.z), (B, Cth * B.y), (D, -Cth * D.y),
          (D, Ce * D.x), (Pf, -Ce * Pf.x), (Pf, Cthp * Pf.y), (A, -Cthp * A.y),
          (O4, Cz4 * Pf.z), (O1, -Cz4 * Pf.z), (O1, Cz * N.z)]
    LM = LagrangesMethod(La, q, forcelist=fl, frame=N)
    LM.form_lagranges_equations()
    Mm = LM.mass_matrix
    Fv = LM.forcing

    us = sp.symbols("u0:7")
    qs = sp.symbols("q0:7")
    sub = dict(zip(qd, us))
    sub.update(dict(zip(q, qs)))

    def S(x):
        return sp.sympify(x).subs(sub)

    # kinematics for the cutter loads: O3 and the DCM whose columns are C's axes in N
    O3v = O3.pos_from(O)
    r3 = [S(O3v.dot(ax)) for ax in (N.x, N.y, N.z)]
    R_NC = sp.Matrix(3, 3, lambda i, j: S([N.x, N.y, N.z][i].dot([C.x, C.y, C.z][j])))
    Mms = Mm.subs(sub)
    Fvs = Fv.subs(sub)
    # linearisation about a state with zero velocity and zero loads (eq. 8-10)
    zero = {u: 0 for u in us}
    zero.update({L: 0 for L in Ls})
    F0 = Fvs.subs(zero)
    K = -F0.jacobian(qs)
    Cd = -Fvs.jacobian(us).subs(zero)
    Vs = S(V)
    T_kin = S(sum(b.kinetic_energy(N) for b in (body1, body2, body3, body4)))
    return dict(qs=qs, us=us, p=p, loads=Ls, M=Mms, F=Fvs, r3=r3, R_NC=R_NC, K=K, C=Cd,
                V=Vs, T=T_kin)


def _codegen(name, exprs, shape):
    """numpy source of ``name(q, u, p, loads)`` returning an array ``(B,) + shape``.

    ``q, u`` have shape (B, 7), ``p`` (B, n_p), ``loads`` (B, 7); the expressions are
    flattened in C order and share one ``sympy.cse`` pass.
    """
    import sympy as sp
    from sympy.printing.numpy import NumPyPrinter
    flat = [sp.sympify(x) for x in exprs]
    repl, red = sp.cse(flat, symbols=sp.numbered_symbols("x"), optimizations="basic")
    pr = NumPyPrinter({"fully_qualified_modules": True})
    lines = [f"def {name}(q, u, p, loads):",
             f"    out = numpy.zeros(q.shape[:-1] + {tuple(shape)!r})",
             "    o = out.reshape(q.shape[:-1] + (-1,))"]
    for i in range(7):
        lines.append(f"    q{i} = q[..., {i}]; u{i} = u[..., {i}]")
    for i, n in enumerate(P_NAMES):
        lines.append(f"    {n} = p[..., {i}]")
    for i, n in enumerate(LOAD_NAMES):
        lines.append(f"    {n} = loads[..., {i}]")
    for s, x in repl:
        lines.append(f"    {s} = {pr.doprint(x)}")
    for k, x in enumerate(red):
        if x != 0:
            lines.append(f"    o[..., {k}] = {pr.doprint(x)}")
    lines.append("    return out")
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class GeneratedModel:
    """The generated numerical functions (all batched over a leading axis).

    Attributes
    ----------
    mass_matrix : callable (q, u, p, loads) -> ndarray, shape (B, 7, 7)  [kg, kg m, kg m^2]
    forcing : callable -> ndarray, shape (B, 7)  [N, N m]
        Right-hand side ``F(q, u)`` of ``M u' = F`` (eq. 7), loads included.
    wheel_centre : callable -> ndarray, shape (B, 3)  [m]
        Position of O3 (cutter-wheel centre) in N.
    wheel_dcm : callable -> ndarray, shape (B, 3, 3)
        Columns: the wheel frame C's axes in N components.
    stiffness, damping : callable -> ndarray, shape (B, 7, 7)
        ``K = -dF/dq`` and ``C = -dF/du`` at zero velocity and zero loads.
    kinematics : callable -> ndarray, shape (B, 12)
        O3 (3) and the wheel DCM (9, C order) in one pass.
    dynamics6 : callable -> ndarray, shape (B, 42)
        The first six rows and columns of M (36, C order) and of F (6): the equations
        of the six free coordinates when ``phi`` is prescribed.
    potential, kinetic : callable -> ndarray, shape (B,)  [J]
    source : str
        The generated module's text.
    backend : str
        ``"c"`` (kinematics and dynamics6 compiled, :mod:`miner.compiled`) or ``"numpy"``.
    numpy_kinematics, numpy_dynamics6 : callable
        The numpy versions of those two (the C ones are checked against them).
    """

    mass_matrix: object
    forcing: object
    wheel_centre: object
    wheel_dcm: object
    stiffness: object
    damping: object
    potential: object
    kinetic: object
    kinematics: object
    dynamics6: object
    source: str
    backend: str = "numpy"
    numpy_kinematics: object = None
    numpy_dynamics6: object = None


def _cache_dir() -> Path:
    base = os.environ.get("MINER_CACHE_DIR")
    if base:
        return Path(base)
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "ufcmt-miner"


def generate_sources() -> tuple[str, str]:
    """Derive the model with sympy once; return the generated numpy module's text and
    the C text of the hot functions (:mod:`miner.compiled`)."""
    from .compiled import c_function
    d = _derive()
    parts = ["# generated by miner.model.generate_source(); do not edit\nimport numpy\n\n"]
    parts.append(_codegen("mass_matrix", list(d["M"]), (7, 7)))
    parts.append(_codegen("forcing", list(d["F"]), (7,)))
    parts.append(_codegen("wheel_centre", d["r3"], (3,)))
    parts.append(_codegen("wheel_dcm", list(d["R_NC"]), (3, 3)))
    parts.append(_codegen("stiffness", list(d["K"]), (7, 7)))
    parts.append(_codegen("damping", list(d["C"]), (7, 7)))
    kin = list(d["r3"]) + list(d["R_NC"])
    parts.append(_codegen("kinematics", kin, (12,)))
    M6 = [d["M"][i, j] for i in range(6) for j in range(6)]
    dyn = M6 + [d["F"][i] for i in range(6)]
    parts.append(_codegen("dynamics6", dyn, (42,)))
    parts.append(_codegen("potential", [d["V"]], ()))
    parts.append(_codegen("kinetic", [d["T"]], ()))
    names = (Q_NAMES, P_NAMES, LOAD_NAMES)
    c_src = ("/* generated by miner.model.generate_sources(); do not edit */\n#include <math.h>\n\n"
             + c_function("kinematics", kin, *names) + "\n" + c_function("dynamics6", dyn, *names))
    return "\n".join(parts), c_src


def generate_source() -> str:
    """Derive the model with sympy and return the generated numpy module's text."""
    return generate_sources()[0]


@functools.lru_cache(maxsize=2)
def generated_model(backend: str | None = None) -> GeneratedModel:
    """The generated functions, derived once and cached on disk.

    The cache key is the hash of the derivation's and the code generators' source, the
    coordinate/parameter names and the sympy version, so any change of the derivation
    regenerates the code, and a docstring edit elsewhere does not (``MINER_CACHE_DIR``
    overrides the cache directory).

    ``kinematics`` and ``dynamics6`` are the compiled C functions of
    :mod:`miner.compiled` where a C compiler is available, else the numpy ones
    (``backend="numpy"`` or ``MINER_BACKEND=numpy`` forces numpy; the numpy versions
    are always in ``numpy_kinematics`` and ``numpy_dynamics6``).
    """
    import inspect
    import sympy
    from . import compiled
    basis = "".join(inspect.getsource(f) for f in (_derive, _codegen, generate_sources,
                                                   compiled.c_function))
    basis += repr((Q_NAMES, P_NAMES, LOAD_NAMES)) + sympy.__version__
    key = hashlib.sha256(basis.encode()).hexdigest()[:16]
    path = _cache_dir() / f"miner_model_{key}.py"
    cpath = path.with_suffix(".c")
    if path.exists() and cpath.exists():
        src, c_src = path.read_text(), cpath.read_text()
    else:
        log.info("deriving the miner model with sympy (cached in %s)", path)
        src, c_src = generate_sources()
        path.parent.mkdir(parents=True, exist_ok=True)
        for text, target in ((src, path), (c_src, cpath)):
            with tempfile.NamedTemporaryFile("w", dir=path.parent, delete=False,
                                             suffix=".tmp") as f:
                f.write(text)
            os.replace(f.name, target)
    spec = importlib.util.spec_from_loader(f"miner._generated_{key}", loader=None)
    mod = importlib.util.module_from_spec(spec)
    exec(compile(src, str(path), "exec"), mod.__dict__)
    sys.modules.setdefault(spec.name, mod)
    cfun = None if backend == "numpy" else compiled.load(c_src, path.parent)
    kin, dyn = (cfun["kinematics"], cfun["dynamics6"]) if cfun else (mod.kinematics, mod.dynamics6)
    return GeneratedModel(mod.mass_matrix, mod.forcing, mod.wheel_centre, mod.wheel_dcm,
                          mod.stiffness, mod.damping, mod.potential, mod.kinetic,
                          kin, dyn, src, "c" if cfun else "numpy", mod.kinematics,
                          mod.dynamics6)
