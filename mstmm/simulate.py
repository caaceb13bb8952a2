"""Time simulation of the modal state-space model, exact for inputs held over each step.

The modal model ``x' = A x + B u``, ``y = C x + D u`` of
:func:`mstmm.response.modal_state_space` is block diagonal in pairs
``(position, velocity)``: one pair per mode (``q_s, q_s'``) and one per ground
double integrator (``x_g, v_g``).  Each pair is discretised exactly for a zero-order
hold on the inputs (the matrix exponential of the augmented block), and its sampled
response is a second-order recursive filter, run with :func:`scipy.signal.lfilter`
in chunks (memory independent of the record length).

:func:`discretize_zoh` gives the same exact discretisation as one dense pair
``(Ad, Bd)`` -- what a co-simulation step (the FMU) applies.

References
----------
.. [1] G. F. Franklin, J. D. Powell, M. Workman, *Digital Control of Dynamic Systems*,
       3rd ed., Addison-Wesley 1998, sec. 4.3.3 (exact zero-order-hold equivalent,
       ``Phi = e^(A h)``, ``Gamma = int_0^h e^(A s) ds B``, via the exponential of the
       augmented matrix ``[[A, B], [0, 0]]``).
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import expm
from scipy.signal import lfilter

from mstmm.elements import plain

__all__ = ["discretize_zoh", "discretize_foh", "simulate", "SimulationResult", "modal_pairs"]


def discretize_zoh(A, B, dt: float):
    """Exact zero-order-hold discretisation.

    Parameters
    ----------
    A : ndarray, shape (n, n)
    B : ndarray, shape (n, p)
    dt : float  [s]
        Step (> 0).

    Returns
    -------
    Ad : ndarray, shape (n, n)
        ``e^(A dt)``.
    Bd : ndarray, shape (n, p)
        ``int_0^dt e^(A s) ds B``  (ref. [1]).
    """
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"step size must be finite and > 0, got {plain(dt)!r}")
    A = np.asarray(A, float)
    B = np.asarray(B, float)
    n, p = B.shape
    M = np.zeros((n + p, n + p))
    M[:n, :n] = A * dt
    M[:n, n:] = B * dt
    E = expm(M)
    return E[:n, :n].copy(), E[:n, n:].copy()


def discretize_foh(A, B, dt: float):
    """Exact discretisation for inputs linear over the step (``u = u_k + s du_k``).

    Returns
    -------
    Ad, Bd0, Bd1 : ndarray
        ``x[k+1] = Ad x[k] + Bd0 u[k] + Bd1 du[k]`` with ``Bd0`` the ZOH matrix of
        :func:`discretize_zoh` and ``Bd1 = int_0^dt e^(A (dt - s)) s ds B`` (the exponential
        of ``[[A, B, 0], [0, 0, I], [0, 0, 0]] dt``; ref. [1], the triangle-hold
        construction).
    """
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"step size must be finite and > 0, got {plain(dt)!r}")
    A = np.asarray(A, float)
    B = np.asarray(B, float)
    n, p = B.shape
    M = np.zeros((n + 2 * p, n + 2 * p))
    M[:n, :n] = A * dt
    M[:n, n:n + p] = B * dt
    M[n:n + p, n + p:] = np.eye(p) * dt
    E = expm(M)
    return E[:n, :n].copy(), E[:n, n:n + p].copy(), E[:n, n + p:].copy()


def modal_pairs(A, B=None):
    """The ``(position, velocity)`` state pairs of a block-diagonal modal ``A``.

    A pair ``(i, j)`` has ``x_i' = x_j`` and ``x_j' = a x_i + b x_j + B_j u``; every
    state belongs to exactly one pair and no pair is coupled to another.

    Returns
    -------
    list of (int, int)

    Raises
    ------
    ValueError
        ``A`` (or ``B``) is not of that form.
    """
    A = np.asarray(A, float)
    n = A.shape[0]
    pairs, used = [], set()
    for i in range(n):
        nz = np.flatnonzero(A[i])
        if nz.size == 1 and A[i, nz[0]] == 1.0 and nz[0] != i:
            j = int(nz[0])
            if i in used or j in used:
                raise ValueError(f"state {i} or {j} belongs to two pairs")
            pairs.append((i, j))
            used |= {i, j}
    if len(used) != n:
        raise ValueError(f"A is not in modal (position, velocity) pairs: states "
                         f"{sorted(set(range(n)) - used)} unpaired")
    for i, j in pairs:
        allowed = np.zeros(n, bool)
        allowed[[i, j]] = True
        if np.any(A[j, ~allowed] != 0):
            raise ValueError(f"velocity state {j} is coupled outside its pair")
        if B is not None and np.any(np.asarray(B)[i] != 0):
            raise ValueError(f"position state {i} is driven directly by an input")
    return sorted(pairs)


@dataclass
class SimulationResult:
    """Sampled response of a linear model.

    Attributes
    ----------
    time : ndarray, shape (n_samples,)  [s]
    y : ndarray, shape (n_samples, n_out)
        Outputs in SI units (m, m/s, m/s^2).
    outputs, inputs : list of str
    dt : float  [s]
    info : dict
        Method and settings.
    """

    time: np.ndarray
    y: np.ndarray
    outputs: list
    inputs: list
    dt: float
    info: dict = field(default_factory=dict)

    def channel(self, name: str) -> np.ndarray:
        """One output, shape (n_samples,)."""
        return self.y[:, self.outputs.index(name)]

    def plot(self, names=None, ax=None):
        """Outputs against time (matplotlib)."""
        import matplotlib.pyplot as plt
        if ax is None:
            _, ax = plt.subplots()
        for name in names or self.outputs:
            ax.plot(self.time, self.channel(name), label=name)
        ax.set_xlabel("time [s]")
        ax.grid(True, alpha=0.3)
        ax.legend()
        return ax


def _pair_filter(a, b, g, dt):
    """Sampled position of ``q'' = a q + b q' + g p`` for ZOH ``p``, and its velocity.

    Returns ``(den, num, num_v, row)``: the z^-1 polynomials of ``H_q(z) = (1, 0) (z I -
    Phi)^-1 Gamma`` and ``H_v(z) = (0, 1) (z I - Phi)^-1 Gamma``, and the coefficients
    ``(phi00, phi01, gamma0)`` of the first row of the exact step ``q[k+1] = phi00 q[k] +
    phi01 v[k] + gamma0 p[k]``, which gives the velocity ``v[k]`` from two positions
    without a second filter where ``phi01`` is not small.
    """
    Phi, Gam = discretize_zoh(np.array([[0.0, 1.0], [a, b]]), np.array([[0.0], [g]]), dt)
    Gam = Gam[:, 0]
    den = np.array([1.0, -(Phi[0, 0] + Phi[1, 1]), Phi[0, 0] * Phi[1, 1] - Phi[0, 1] * Phi[1, 0]])
    # c adj(zI - Phi) Gamma = z (c Gamma) + c [[-Phi11, Phi01], [Phi10, -Phi00]] Gamma
    num = np.array([0.0, Gam[0], -Phi[1, 1] * Gam[0] + Phi[0, 1] * Gam[1]])
    num_v = np.array([0.0, Gam[1], Phi[1, 0] * Gam[0] - Phi[0, 0] * Gam[1]])
    return den, num, num_v, (Phi[0, 0], Phi[0, 1], Gam[0])


def simulate(ss, dt: float, u, *, outputs=None, feedthrough: str = "current",
             chunk: int = 1 << 16, threads: int | None = None) -> SimulationResult:
    """Response of a modal state-space model to inputs held over each step, from rest.

    Parameters
    ----------
    ss : ModalStateSpace
        From :func:`mstmm.response.modal_state_space` (any object with ``A B C D``,
        ``inputs`` and ``outputs`` in modal pair form, see :func:`modal_pairs`).
    dt : float  [s]
        Sample interval; ``u[k]`` is held on ``[k dt, (k+1) dt)``.
    u : array_like, shape (n_samples, n_in)
        Inputs in the order of ``ss.inputs`` (N, m/s^2).
    outputs : sequence of str, optional
        Output channels to compute (default: all of ``ss.outputs``).
    feedthrough : {"current", "previous"}
        ``"current"``: ``y[k] = C x[k] + D u[k]`` (the discrete-time convention of
        :func:`scipy.signal.dlsim`).  ``"previous"``: ``y[k] = C x[k] + D u[k-1]``
        for ``k >= 1`` -- what a co-simulation master records right after the step
        that ended at ``t_k``, before it sets the next input (FMPy's
        ``simulate_fmu``).
    chunk : int
        Samples per block (bounds the memory).
    threads : int, optional
        Threads that run the modal pairs' filters (``lfilter`` releases the GIL);
        default: the number of CPUs.  The result does not depend on it.

    Returns
    -------
    SimulationResult
        ``y[0]`` is at ``t = 0`` (state at rest).
    """
    if feedthrough not in ("current", "previous"):
        raise ValueError(f"feedthrough must be 'current' or 'previous', got {feedthrough!r}")
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be finite and > 0, got {plain(dt)!r}")
    u = np.asarray(u, float)
    if u.ndim == 1:
        u = u[:, None]
    n_in = len(ss.inputs)
    if u.ndim != 2 or u.shape[1] != n_in:
        raise ValueError(f"u must have shape (n_samples, {n_in}) for inputs {ss.inputs}, "
                         f"got {u.shape}")
    if not np.all(np.isfinite(u)):
        bad = np.argwhere(~np.isfinite(u))[0]
        raise ValueError(f"input {ss.inputs[bad[1]]!r} is not finite at sample {bad[0]}")
    names = list(outputs) if outputs is not None else list(ss.outputs)
    rows = [ss.outputs.index(o) for o in names]
    A, B = np.asarray(ss.A, float), np.asarray(ss.B, float)
    C, D = np.asarray(ss.C, float)[rows], np.asarray(ss.D, float)[rows]
    pairs = [(i, j) for i, j in modal_pairs(A, B)
             if np.any(B[j] != 0) and (np.any(C[:, i] != 0) or np.any(C[:, j] != 0))]
    filters = [_pair_filter(A[j, i], A[j, j], 1.0, dt) for i, j in pairs]
    Bv = np.array([B[j] for _, j in pairs]).reshape(len(pairs), n_in)   # (npair, n_in)
    Cq = np.array([C[:, i] for i, _ in pairs]).reshape(len(pairs), -1).T  # (n_out, npair)
    Cv = np.array([C[:, j] for _, j in pairs]).reshape(len(pairs), -1).T
    # v[k] = (q[k+1] - phi00 q[k] - gamma0 p[k]) / phi01, folded into the output map:
    # y = Cq q + Cv v = (Cq - Cv phi00/phi01) q[k] + (Cv/phi01) q[k+1] - (Cv gamma0/phi01) p[k]
    p00, p01, g0 = (np.array([f[3][i] for f in filters]) for i in range(3))
    # phi01 = e^(-zeta w h) sin(w_d h) / w_d vanishes where w_d h = n pi: there the
    # velocity from two positions is ill-conditioned, and such pairs (|phi01| below a
    # quarter of min(h, 1/w)) run a second filter for v instead
    w_n = np.sqrt(np.abs([A[j, i] for i, j in pairs])) if pairs else np.zeros(0)
    scale = np.minimum(dt, 1.0 / np.maximum(w_n, 1e-300))
    derive = np.abs(p01) >= 0.25 * scale
    direct = np.flatnonzero(~derive)
    safe = np.where(derive, p01, 1.0)
    C_qq = np.vstack([np.where(derive, Cq - Cv * (p00 / safe), Cq),
                      np.where(derive, Cv / safe, 0.0)])     # on [q[k]; q[k+1]]
    Cv_direct = Cv[:, direct]
    n_out = len(rows)
    # the p[k] term is an input feedthrough: -Cv gamma0/phi01 Bv u[k]
    D_p = -(np.where(derive, Cv * (g0 / safe), 0.0)) @ Bv
    D_now = D + D_p if feedthrough == "current" else D_p
    zq = [np.zeros(2) for _ in pairs]
    zv = {int(k): np.zeros(2) for k in direct}
    n = u.shape[0]
    # threads pay off for long records only (pool start-up ~ a 65k-sample filter)
    workers = 1 if n <= chunk else max(1, min(len(pairs), threads or os.cpu_count() or 1))
    pool = ThreadPoolExecutor(workers) if workers > 1 else None
    y = np.empty((n, n_out))
    Q = np.empty((len(pairs), min(chunk, n) + 1))      # rows contiguous for lfilter
    V = np.empty((direct.size, min(chunk, n)))
    for a in range(0, n, chunk):
        uc = u[a:a + chunk]
        m = uc.shape[0]
        P = Bv @ uc.T                                  # modal forces, (npair, m)
        def run(k, P=P, m=m):
            den, num, num_v, _ = filters[k]
            Q[k, :m], zq[k] = lfilter(num, den, P[k], zi=zq[k])
            Q[k, m] = zq[k][0]                         # q[k+1] after the last sample (b0 = 0)
            if k in zv:
                i = int(np.searchsorted(direct, k))
                V[i, :m], zv[k] = lfilter(num_v, den, P[k], zi=zv[k])
        if pool is None:
            for k in range(len(pairs)):
                run(k)
        else:
            list(pool.map(run, range(len(pairs))))
        Z = C_qq @ Q[:, :m + 1]                        # (2 n_out, m + 1)
        yc = Z[:n_out, :m] + Z[n_out:, 1:m + 1] + D_now @ uc.T
        if direct.size:
            yc += Cv_direct @ V[:, :m]
        if feedthrough == "previous":
            prev = u[max(a - 1, 0):a + m - 1] if a else np.vstack([uc[:1], uc[:-1]])
            yc += D @ prev.T
        y[a:a + m] = yc.T
    if pool is not None:
        pool.shutdown()
    return SimulationResult(np.arange(n) * dt, y, names, list(ss.inputs), float(dt),
                            {"method": "exact ZOH, a second-order section per modal pair "
                                       "(scipy.signal.lfilter)", "pairs": len(pairs),
                             "feedthrough": feedthrough})
