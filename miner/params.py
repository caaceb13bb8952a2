"""Parameters of the mobile-miner model: loading and validating the model file.

The bundled file is ``miner/data/miner_22h.toml``; every value in it states its source or
basis.  :func:`load_params` returns a frozen :class:`MinerParams`; bad input raises
:class:`ParameterError` naming the file, the entry and the field.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Mapping

from .model import P_NAMES

DATA_DIR = Path(__file__).resolve().parent / "data"
DEFAULT_MODEL = DATA_DIR / "miner_22h.toml"

#: parameters given in the file (the rest positions and dampings are derived)
FILE_PARAMS = ("m1", "m2", "m3", "m4", "I40", "I44", "I41", "I11", "I2", "I12", "I30", "I3",
               "L2", "L3", "g", "k1", "k2", "ke", "kt", "k4", "k4p")
STIFFNESSES = ("k1", "k2", "ke", "kt", "k4", "k4p")
DAMPINGS = ("c1", "c2", "ce", "ctw", "c4p", "cthp")


class ParameterError(ValueError):
    """Invalid model file: the message names the file, the entry and the field."""

    def __init__(self, source, entry, fld, detail):
        self.source, self.entry, self.field, self.detail = str(source), entry, fld, detail
        super().__init__(f"{source}, entry '{entry}', field '{fld}': {detail}")


def _num(src, entry, fld, x, *, positive=True, allow_zero=False):
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        raise ParameterError(src, entry, fld, f"must be a number, got {x!r}")
    x = float(x)
    if not math.isfinite(x):
        raise ParameterError(src, entry, fld, f"must be finite, got {x!r}")
    if positive and (x < 0 or (x == 0 and not allow_zero)):
        raise ParameterError(src, entry, fld, f"must be > 0, got {x!r}")
    return x


@dataclass(frozen=True)
class MinerParams:
    """Validated physical, operating and cutting parameters (SI units).

    Attributes
    ----------
    values : dict  name -> float
        Masses [kg], inertias [kg m^2], lengths [m], g [m/s^2], stiffnesses [N/m, N m/rad].
    damping_ratio : float
        Fraction of critical damping per uncoupled DOF (dampings are derived from it).
    swing, tilt : float  [rad]
        Operating point (thesis 7.1).
    penetration : float  [m]
        Nominal cutter penetration p0.
    omega : float  [rad/s]
        Cutter-wheel speed.
    ucs, bts : float  [Pa]
        Rock uniaxial compressive and Brazilian tensile strength.
    cutter : dict
        ``diameter`` [m], ``tip_width`` [m], ``spacing`` [m], ``Cc`` [-].
    wheel : dict
        ``radius`` [m], layout integers, ``gage_inclination_deg``, ``width`` [m],
        ``contact_arc_deg``.
    t_end, t_drop, dt : float  [s]
    damping_scale : dict  damping name -> factor (1 by default; study 2)
    source : str
    dampings : dict  damping name -> value [N s/m, N m s/rad]
        The reference machine's dampings, ``c_i = 2 zeta sqrt(k_i M_ii)`` with the
        stiffnesses of the model file and ``M_ii`` the mass matrix's diagonal at the
        operating point (:func:`miner.assembly.reference_dampings`).  Computed once
        when the parameters are built and kept by :meth:`with_values`: a stiffness
        study varies the stiffnesses alone, and study 2 scales these values
        (:meth:`damping`).
    priors : dict  name -> value
        The hand estimates a calibrated parameter started from (the file's ``prior``
        keys; :func:`miner.modal.calibrate` starts there).
    """

    values: Mapping[str, float]
    damping_ratio: float
    swing: float
    tilt: float
    penetration: float
    omega: float
    ucs: float
    bts: float
    cutter: Mapping[str, float]
    wheel: Mapping[str, object]
    t_end: float
    t_drop: float
    dt: float
    damping_scale: Mapping[str, float] = field(default_factory=dict)
    source: str = "<memory>"
    dampings: Mapping[str, float] = field(default_factory=dict)
    priors: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self):
        for n in FILE_PARAMS:
            if n not in self.values:
                raise ParameterError(self.source, n, "value", "missing")
            _num(self.source, n, "value", self.values[n])
        for n, s in self.damping_scale.items():
            if n not in DAMPINGS:
                raise ParameterError(self.source, n, "damping_scale", f"unknown damping, one of {DAMPINGS}")
            _num(self.source, n, "damping_scale", s, allow_zero=True)
        if not 0 <= self.damping_ratio < 1:
            raise ParameterError(self.source, "damping", "ratio", f"must be in [0, 1), got {self.damping_ratio}")
        if not 0 < self.penetration < self.cutter["diameter"] / 2:
            raise ParameterError(self.source, "operating_point", "penetration",
                                 f"must be in (0, cutter radius), got {self.penetration}")
        if not 0 <= self.t_drop < self.t_end:
            raise ParameterError(self.source, "simulation", "t_drop", "must be in [0, t_end)")
        w = self.wheel
        if w["segments"] * (w["face_per_segment"] + w["gage_per_segment"]) != w["n_cutters"]:
            raise ParameterError(self.source, "wheel", "n_cutters",
                                 "must equal segments x (face_per_segment + gage_per_segment)")
        if len(w["gage_inclination_deg"]) != w["gage_per_segment"]:
            raise ParameterError(self.source, "wheel", "gage_inclination_deg",
                                 "needs one angle per gage cutter of a segment")
        if not self.dampings:
            from .assembly import reference_dampings
            object.__setattr__(self, "dampings", reference_dampings(
                self.values, q_operating(self), self.damping_ratio))
        for n in DAMPINGS:
            if n not in self.dampings:
                raise ParameterError(self.source, n, "damping", "missing")
            _num(self.source, n, "damping", self.dampings[n], allow_zero=True)

    def damping(self) -> dict:
        """The case's dampings: the reference dampings times :attr:`damping_scale`
        [N s/m, N m s/rad]."""
        return {c: float(self.dampings[c]) * float(self.damping_scale.get(c, 1.0))
                for c in DAMPINGS}

    def with_values(self, **changes) -> "MinerParams":
        """A copy with some ``values`` replaced (e.g. scaled stiffnesses); the dampings
        stay those of the reference machine."""
        v = dict(self.values)
        for k, x in changes.items():
            if k not in v:
                raise ParameterError(self.source, k, "value", "unknown parameter")
            v[k] = float(x)
        return replace(self, values=v)

    def with_damping_scale(self, **scale) -> "MinerParams":
        s = dict(self.damping_scale)
        s.update({k: float(x) for k, x in scale.items()})
        return replace(self, damping_scale=s)


def load_params(path: str | Path | None = None) -> MinerParams:
    """Read and validate a miner model file (default: the bundled Mobile Miner 22H)."""
    path = Path(path) if path is not None else DEFAULT_MODEL
    try:
        doc = tomllib.loads(path.read_text())
    except OSError as err:
        raise ParameterError(path, "-", "-", f"cannot read: {err}") from None
    except tomllib.TOMLDecodeError as err:
        raise ParameterError(path, "-", "-", f"TOML syntax error: {err}") from None
    src = str(path)

    def sect(name):
        if name not in doc or not isinstance(doc[name], dict):
            raise ParameterError(src, name, "-", "missing table")
        return doc[name]

    pars = sect("parameters")
    values, priors = {}, {}
    for n, entry in pars.items():
        if n not in FILE_PARAMS:
            raise ParameterError(src, n, "-", f"unknown parameter; allowed: {', '.join(FILE_PARAMS)}")
        if not isinstance(entry, dict) or "value" not in entry:
            raise ParameterError(src, n, "value", "missing")
        if not str(entry.get("source", "")).strip():
            raise ParameterError(src, n, "source", "every parameter needs its source or basis")
        values[n] = _num(src, n, "value", entry["value"])
        if "prior" in entry:
            priors[n] = _num(src, n, "prior", entry["prior"])
    for n in FILE_PARAMS:
        if n not in values:
            raise ParameterError(src, n, "value", "missing")

    def get(sec, key, **kw):
        s = sect(sec)
        if key not in s:
            raise ParameterError(src, sec, key, "missing")
        return _num(src, sec, key, s[key], **kw)

    w = sect("wheel")
    wheel = {"radius": get("wheel", "radius"), "width": get("wheel", "width"),
             "contact_arc_deg": get("wheel", "contact_arc_deg")}
    for k in ("n_cutters", "segments", "face_per_segment", "gage_per_segment"):
        x = w.get(k)
        if isinstance(x, bool) or not isinstance(x, int) or x < 0:
            raise ParameterError(src, "wheel", k, f"must be an integer >= 0, got {x!r}")
        wheel[k] = x
    gi = w.get("gage_inclination_deg", [])
    if not isinstance(gi, list):
        raise ParameterError(src, "wheel", "gage_inclination_deg", "must be a list of angles")
    wheel["gage_inclination_deg"] = [_num(src, "wheel", "gage_inclination_deg", a) for a in gi]
    cutter = {k: get("cutter", k) for k in ("diameter", "tip_width", "spacing", "Cc")}
    return MinerParams(
        values=values, damping_ratio=get("damping", "ratio", allow_zero=True),
        swing=math.radians(get("operating_point", "swing_deg", positive=False)),
        tilt=math.radians(get("operating_point", "tilt_deg", positive=False)),
        penetration=get("operating_point", "penetration"),
        omega=get("operating_point", "rpm") * 2 * math.pi / 60,
        ucs=get("rock", "UCS"), bts=get("rock", "BTS"), cutter=cutter, wheel=wheel,
        t_end=get("simulation", "t_end"), t_drop=get("simulation", "t_drop", allow_zero=True),
        dt=get("simulation", "dt"), source=src, priors=priors)


def q_operating(par: MinerParams):
    """The operating point [z, e, theta, zp, thetap, tw, phi] (thesis 7.1) [m, rad]."""
    import numpy as np
    return np.array([0.0, par.tilt, par.swing, 0.0, 0.0, 0.0, 0.0])


def base_vector(par: MinerParams):
    """Parameter vector in :data:`miner.model.P_NAMES` order, dampings and rest
    positions still zero (:func:`miner.simulate.prepare` fills them in)."""
    import numpy as np
    p = np.zeros(len(P_NAMES))
    for i, n in enumerate(P_NAMES):
        if n in par.values:
            p[i] = par.values[n]
    return p
