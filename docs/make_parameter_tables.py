"""Regenerate section 4 of docs/ufcmt_model.md from mstmm/models/ufcmt_prior.toml.

Usage: python docs/make_parameter_tables.py   (rewrites the section in place)
"""

import re
from pathlib import Path

import numpy as np

from mstmm.elements import Beam, Hinge, RigidBody
from mstmm.modelfile import load_model, package_file

DOC = Path(__file__).with_name("ufcmt_model.md")


def g(x):
    return "[" + ", ".join(f"{v:.4g}" for v in np.ravel(x)) + "]"


def tables(system) -> str:
    out = ["## 4. Parameter tables (generated from `ufcmt_prior.toml` by "
           "`docs/make_parameter_tables.py`)", "", "### Rigid bodies", "",
           "| id | name | kind | mass [kg] | cm [m] | inertia diag [kg m^2] | bounds [m] | source |",
           "|---|---|---|---|---|---|---|---|"]
    for b in system.bodies:
        if isinstance(b, RigidBody):
            box = "-" if b.bounds is None else f"{g(b.bounds[0])} .. {g(b.bounds[1])}"
            out.append(f"| {b.id} | {b.name} | {b.kind} | {b.mass:.4g} | {g(b.cm)} | "
                       f"{g(np.diag(b.inertia))} | {box} | {b.note} |")
    out += ["", "### Beams", "", "| id | name | start -> end [m] | E [Pa] | rho | A [m^2] | "
            "Iy, Iz, J [m^4] | source |", "|---|---|---|---|---|---|---|---|"]
    for b in system.bodies:
        if isinstance(b, Beam):
            out.append(f"| {b.id} | {b.name} | {g(b.start)} -> {g(b.end)} | {b.E:.3g} | "
                       f"{b.rho:g} | {b.A:.4g} | {g([b.Iy, b.Iz, b.J])} | {b.note} |")
    out += ["", "### Hinges", "", "| id | name | between | at [m] | k [N/m] | kr [N m/rad] | "
            "source |", "|---|---|---|---|---|---|---|"]
    for h in system.elements:
        if isinstance(h, Hinge):
            out.append(f"| {h.id} | {h.name} | {h.between[0]} - {h.between[1]} | {g(h.at)} | "
                       f"{g(h.k)} | {g(h.kr)} | {h.note} |")
    return "\n".join(out) + "\n\n"


if __name__ == "__main__":
    text = DOC.read_text()
    new = tables(load_model(package_file("ufcmt_prior.toml")))
    text = re.sub(r"(?ms)^## 4\. Parameter tables.*?(?=^## 5\.)", lambda m: new, text)
    DOC.write_text(text)
    print(f"rewrote section 4 of {DOC}")
