"""Structure improvement: a stiffer tool-holder clamp (waviness paper sec. 5).

Hinge 30 (tool holder 29 to the head's arm) along z from 9.5e7 to 1.2e8 N/m, set
through the FMU's tunable parameter ``hinge30.k_z`` (the FMU re-solves its modes at
initialisation; the library engine uses :func:`mstmm.parameters.set_parameter`). Before
and after: Table 3 mode 17 (the tool holder along z; the model mode given by the model
file's reference modes), the tool-tip displacement relative to the workpiece in the cut
(:func:`scenarios.cutting.run_cutting`) and the PSD1 PV of the surface
(:func:`scenarios.surface.run_surface`).

References
----------
.. [1] waviness paper sec. 5: "The 17th modal frequency is raised from 946.69 Hz ... by
       increasing the z-axis stiffness of Hinge 30 from 9.5e7 to 1.2e8 N/m"; "The PV value
       decreases by 11.2 % from 78.95 to 70.09 nm" (Figs. 19, 21).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from scenarios import engine as eng
from scenarios import reference as ref
from scenarios.cutting import run_cutting
from scenarios.surface import DEFAULT_CHORDS, chords_note, run_surface

__all__ = ["ImprovementResult", "run_improvement", "write_outputs"]


@dataclass
class ImprovementResult:
    """Before/after runs of :func:`run_improvement` (SI units)."""

    k_before: float
    k_after: float
    holder_mode: int                       # model mode number of Table 3 mode 17
    cutting: tuple                         # (before, after) CuttingResult
    surface: tuple                         # (before, after) SurfaceResult
    info: dict = field(default_factory=dict)

    def mode17(self):
        """Holder-mode frequency [Hz] before and after (from the run's own model)."""
        return tuple(float(c.response.modes_hz[self.holder_mode - 1]) for c in self.cutting)

    def displacement_pv(self):
        """Peak-to-peak ``tip_rel_z`` [m] in the cutting window, before and after."""
        return tuple(float(np.ptp(c.response.y["tip_rel_z"][c.in_window()]))
                     for c in self.cutting)

    def to_json(self) -> dict:
        f0, f1 = self.mode17()
        d0, d1 = self.displacement_pv()
        p0, p1 = (s.pv_psd1 * 1e9 for s in self.surface)
        return {
            "scenario": "improvement", "engine": self.cutting[0].response.engine,
            "rpm": self.cutting[0].cond.rpm,
            "hinge30_k_z_before_n_m": self.k_before, "hinge30_k_z_after_n_m": self.k_after,
            "holder_model_mode": self.holder_mode,
            "mode17_before_hz": f0, "mode17_after_hz": f1,
            "paper_mode17_before_hz": ref.MODE17_PAPER_BEFORE_HZ,
            "paper_mode17_after_hz": None,      # withheld in our copy of the paper
            "tip_rel_z_pv_in_cut_before_nm": d0 * 1e9, "tip_rel_z_pv_in_cut_after_nm": d1 * 1e9,
            "pv_before_nm": p0, "pv_after_nm": p1,
            "pv_change_pct": 100.0 * (p1 - p0) / p0,
            "paper_pv_before_nm": ref.PV_PSD1_SIMULATED_NM,
            "paper_pv_after_nm": ref.PV_PSD1_IMPROVED_NM,
            "paper_pv_change_pct": 100.0 * (ref.PV_PSD1_IMPROVED_NM - ref.PV_PSD1_SIMULATED_NM)
            / ref.PV_PSD1_SIMULATED_NM,
            "pv_inner90_before_nm": self.surface[0].info["pv_psd1_inner90_nm"],
            "pv_inner90_after_nm": self.surface[1].info["pv_psd1_inner90_nm"],
            **self.info,
        }

    def plot(self, path=None, show_plot=False):
        """Tool-tip displacement in the cut before/after (like the paper's Fig. 19) and the
        PSD1 profiles along the central arc."""
        plt = eng.pyplot(show_plot)
        fig, ax = plt.subplots(1, 2, figsize=(12, 4.5))
        labels = (f"k_z = {self.k_before:.3g} N/m", f"k_z = {self.k_after:.3g} N/m")
        f17 = self.mode17()
        for c, lab, f in zip(self.cutting, labels, f17):
            t = c.response.time
            m = (t >= c.window[0] - 0.003) & (t <= c.window[1] + 0.01)
            ax[0].plot((t[m] - c.window[0]) * 1e3, c.response.y["tip_rel_z"][m] * 1e9, lw=0.8,
                       label=f"{lab} (mode 17: {f:.1f} Hz)")
        ax[0].axvspan(0, (self.cutting[0].window[1] - self.cutting[0].window[0]) * 1e3,
                      color="0.9", label="in the workpiece")
        ax[0].set(xlabel="time from the tool's entry [ms]", ylabel="tip_rel_z [nm]",
                  title="tool-tip displacement (cf. paper Fig. 19)")
        ax[0].legend(fontsize=8)
        ax[0].grid(alpha=0.3)
        for s, lab in zip(self.surface, labels):
            iy = np.argmin(np.abs(s.x))
            ax[1].plot(s.y * 1e3, s.psd1[:, iy] * 1e9, lw=0.9,
                       label=f"{lab}: PV {s.pv_psd1 * 1e9:.2f} nm")
        ax[1].set(xlabel="y [mm]", ylabel="height in PSD1 band [nm]",
                  title=f"surface along the cut at x = 0 (paper: PV {ref.PV_PSD1_SIMULATED_NM}"
                        f" -> {ref.PV_PSD1_IMPROVED_NM} nm)")
        ax[1].legend(fontsize=8)
        ax[1].grid(alpha=0.3)
        return eng.finish_figure(fig, path, show_plot)


def run_improvement(rpm: float = 280.0, *, k_before=ref.HINGE30_KZ_N_M,
                    k_after=ref.HINGE30_KZ_IMPROVED_N_M, n_positions=None, n_rev=4, dt=1e-4,
                    grid=0.25e-3, engine="fmu", fmu=None, progress=False) -> ImprovementResult:
    """Cutting response and surface with hinge 30's ``k_z`` at ``k_before`` and ``k_after``
    [N/m]; other arguments as :func:`scenarios.surface.run_surface`."""
    n_positions = DEFAULT_CHORDS if n_positions is None else n_positions
    holder = eng.table3_to_model_mode(17)
    cut, surf = [], []
    for k in (k_before, k_after):
        params = {"30.k_z": float(k)}
        cut.append(run_cutting(rpm, n_rev=n_rev, dt=dt, engine=engine, fmu=fmu, params=params,
                               progress=progress))
        surf.append(run_surface(rpm, table_rpms=(rpm,), n_positions=n_positions, n_rev=n_rev,
                                dt=dt, grid=grid, engine=engine, fmu=fmu, params=params,
                                progress=progress))
    return ImprovementResult(float(k_before), float(k_after), holder, tuple(cut), tuple(surf),
                             {"n_positions": n_positions, "n_rev": n_rev, "dt_s": dt,
                              "chords_note": chords_note(n_positions)})


def write_outputs(res: ImprovementResult, out_dir) -> dict:
    """Write ``improvement.png``, ``improvement.csv`` (before/after table with the paper's
    figures) and ``improvement.json``; returns the JSON document."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    doc = res.to_json()
    rows = [("hinge30_k_z_n_m", doc["hinge30_k_z_before_n_m"], doc["hinge30_k_z_after_n_m"],
             ref.HINGE30_KZ_N_M, ref.HINGE30_KZ_IMPROVED_N_M),
            ("mode17_hz", doc["mode17_before_hz"], doc["mode17_after_hz"],
             ref.MODE17_PAPER_BEFORE_HZ, ""),
            ("tip_rel_z_pv_in_cut_nm", doc["tip_rel_z_pv_in_cut_before_nm"],
             doc["tip_rel_z_pv_in_cut_after_nm"], "", ""),
            ("pv_psd1_nm", doc["pv_before_nm"], doc["pv_after_nm"], ref.PV_PSD1_SIMULATED_NM,
             ref.PV_PSD1_IMPROVED_NM)]
    with open(out / "improvement.csv", "w") as fh:
        fh.write("quantity,ours_before,ours_after,paper_before,paper_after\n")
        for r in rows:
            fh.write(",".join(repr(v) if isinstance(v, float) else str(v) for v in r) + "\n")
    res.plot(out / "improvement.png")
    doc["files"] = ["improvement.png", "improvement.csv"]
    (out / "improvement.json").write_text(json.dumps(doc, indent=1))
    return doc
