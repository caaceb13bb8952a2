"""Topology: cut closed loops, orient the tree toward the root, lay out the unknowns.

The result tells, for every element, where its output goes and what feeds each of its
input ends (a child element, a cut, a free end or a fixed end), and lists the boundary
state vectors that make up ``Z_all`` (waviness paper eq. 6) in the paper's order: the
root first, then the other boundaries by element number.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Optional

import numpy as np

from mstmm.elements import GROUND, Beam, Hinge, ModelError, RigidBody

DISP = tuple(range(6))
FORCE = tuple(range(6, 12))


@dataclass(frozen=True)
class Junction:
    """End ``end`` (0 or 1) of hinge ``hinge`` attached to ``body`` (or ground)."""

    hinge: int
    end: int
    body: object  # int or GROUND

    @property
    def label(self) -> str:
        return f"{self.body}/{self.hinge}"


@dataclass
class InputEnd:
    """One input end of an element in the oriented tree.

    kind: ``"child"`` (state comes from element ``child``'s output), ``"cut"`` (boundary
    ``boundary``; ``sign`` +1 on the hinge side, -1 (matrix C) on the body side),
    ``"free"`` or ``"fixed"`` (boundary ``boundary``).
    """

    kind: str
    at: np.ndarray
    child: Optional[int] = None
    boundary: Optional[int] = None
    sign: int = 1
    junction: Optional[Junction] = None


@dataclass
class OrientedElement:
    id: int
    inputs: list
    out_at: np.ndarray
    parent: Optional[int]           # element that receives the output (None: root)
    out_junction: Optional[Junction]
    beam_reversed: bool = False     # beam traversed from `end` to `start`


@dataclass(frozen=True)
class Boundary:
    """A boundary state vector in ``Z_all`` and which of its 12 components are unknown."""

    kind: str                # root_fixed | root_free | cut | free | fixed
    label: str               # e.g. "Z_44,0" or "cut 11/1"
    element: int             # element number that names the boundary
    unknown: tuple           # component indices (0..11) that are unknown
    offset: int = 0          # first column of this boundary in the reduced Z_all

    @property
    def size(self) -> int:
        return len(self.unknown)


@dataclass
class Topology:
    order: list                      # element ids, leaves first (post-order)
    elements: dict                   # id -> OrientedElement
    boundaries: list                 # Boundary, in Z_all order (root first)
    root: int
    cuts: list                       # Junction list (user-named and automatic)
    auto_cuts: list = field(default_factory=list)
    row_labels: list = field(default_factory=list)
    roots: list = field(default_factory=list)   # one per part; parts meet only at ground

    @property
    def n_unknowns(self) -> int:
        return sum(b.size for b in self.boundaries)

    @property
    def n_full(self) -> int:
        """Size of Z_all before the known boundary components are removed (12 each)."""
        return 12 * len(self.boundaries)

    @property
    def n_rows(self) -> int:
        return len(self.row_labels)

    def multi_input_bodies(self):
        return [e for e in self.order if len(self.elements[e].inputs) > 1]


def _parse_cut(text, system, junctions_of):
    try:
        a, b = (int(x) for x in str(text).split("/"))
    except ValueError:
        raise ModelError(f"cut {text!r} must read 'body/hinge', e.g. '11/1'",
                         field="cuts") from None
    for body, hinge in ((a, b), (b, a)):
        el = system.by_id.get(hinge)
        if isinstance(el, Hinge):
            for j in junctions_of.get(body, []):
                if j.hinge == hinge:
                    return j
    raise ModelError(f"cut {text!r}: elements {a} and {b} are not joined (no hinge of one "
                     "attaches to the other)", field="cuts")


def build_topology(system) -> Topology:
    """Cut the loops, orient the tree and lay out ``Z_all`` for ``system``."""
    by_id = system.by_id
    hinges = system.hinges
    junctions_of = {}          # element id -> list of Junction
    ground_ends = []
    for h in hinges:
        for end, body in enumerate(h.between):
            j = Junction(h.id, end, body)
            junctions_of.setdefault(h.id, []).append(j)
            if body == GROUND:
                ground_ends.append(j)
            else:
                junctions_of.setdefault(body, []).append(j)

    # --- components and their roots ------------------------------------------------
    # Parts that meet only at the ground (two machines on one floor) are separate
    # trees, each with a root of its own; ``U_bar`` is then block diagonal.
    comp_of = {}
    components = []
    for el in system.elements:
        if el.id in comp_of:
            continue
        members = [el.id]
        comp_of[el.id] = len(components)
        q = deque([el.id])
        while q:
            e = q.popleft()
            for j in junctions_of.get(e, []):
                if j.body == GROUND:
                    continue
                other = j.body if e == j.hinge else j.hinge
                if other not in comp_of:
                    comp_of[other] = len(components)
                    members.append(other)
                    q.append(other)
        components.append(members)
    grounded_ids = [h.id for h in hinges if h.grounded]
    roots = []
    free_roots = set()
    for members in components:
        mset = set(members)
        if system.root is not None and system.root in mset:
            r = system.root
        else:
            r = next((g for g in grounded_ids if g in mset), None)
        if r is None and grounded_ids:
            raise ModelError(f"element(s) {sorted(members)} are not connected to the ground "
                             "or to the rest of the system (a part that floats beside a "
                             "grounded one is taken to be a missing hinge)",
                             element=members[0], field="between")
        if r is None:
            rigid = [b for b in system.bodies if isinstance(b, RigidBody) and b.id in mset]
            beams_free = [b for b in system.bodies if isinstance(b, Beam) and b.id in mset
                          and len(junctions_of.get(b.id, [])) < 2]
            if rigid:
                r = rigid[0].id
            elif beams_free:
                r = beams_free[0].id
            else:
                raise ModelError("an ungrounded part needs a rigid body or a beam with a "
                                 "free end to serve as root", element=members[0],
                                 field="root")
            free_roots.add(r)
        roots.append(r)
    # the system's root (or the first grounded component) leads
    roots.sort(key=lambda r: (r != system.root, r in free_roots, comp_of[r]))
    root = roots[0]

    cut_set = [_parse_cut(c, system, junctions_of) for c in system.cuts]
    if len(set(cut_set)) != len(cut_set):
        raise ModelError("a junction is cut twice", field="cuts")
    cut_keys = set(cut_set)

    # --- spanning trees by BFS from each root over non-cut junctions ------------------
    parent = {}
    parent_junction = {}
    auto_cuts = []
    tree_edges = set()
    root_ground = {}
    for r in roots:
        parent[r] = None
        parent_junction[r] = None
        queue = deque([r])
        if r not in free_roots:
            root_ground[r] = next(j for j in junctions_of[r] if j.body == GROUND)
        while queue:
            e = queue.popleft()
            for j in junctions_of.get(e, []):
                if j.body == GROUND or j in cut_keys or j == parent_junction[e]:
                    continue
                other = j.body if e == j.hinge else j.hinge
                if j in tree_edges:
                    continue
                if other in parent:
                    auto_cuts.append(j)
                    cut_keys.add(j)
                    continue
                parent[other] = e
                parent_junction[other] = j
                tree_edges.add(j)
                queue.append(other)

    missing = [el.id for el in system.elements if el.id not in parent]
    if missing:
        bad = [c.label for c in cut_set if c.hinge in missing or c.body in missing]
        raise ModelError(f"cut(s) {bad} do not lie on a closed loop: cutting them "
                         f"disconnects element(s) {missing}; the loop cannot be cut there",
                         field="cuts")

    cuts = list(cut_set) + auto_cuts
    # --- boundaries ------------------------------------------------------------------
    pending = []  # (sort key, kind, label, element, unknown, payload)
    for c in cuts:
        pending.append((c.hinge, "cut", f"Z_{c.hinge},0 (cut {c.label})", c.hinge,
                        tuple(range(12)), c))

    oriented = {}
    children = {e: [] for e in parent}
    for e, p in parent.items():
        if p is not None:
            children[p].append(e)

    def loc_of(body_id, j: Junction):
        return np.asarray(by_id[j.hinge].at)

    for eid in parent:
        el = by_id[eid]
        pj = parent_junction[eid]
        inputs = []
        if isinstance(el, Hinge):
            out_at = el.at
            for j in junctions_of[eid]:
                if j == pj or j == root_ground.get(eid):
                    continue
                if j.body == GROUND:
                    pending.append((eid, "fixed", f"Z_{eid},0 (fixed)", eid, FORCE,
                                    ("fixed", eid, len(inputs))))
                    inputs.append(InputEnd("fixed", el.at, junction=j))
                elif j in cut_keys:
                    inputs.append(InputEnd("cut", el.at, junction=j, sign=1))
                else:
                    inputs.append(InputEnd("child", el.at, child=j.body, junction=j))
            if len(inputs) != 1:
                raise ModelError(f"hinge has {len(inputs)} input ends after orientation",
                                 element=eid)
            oriented[eid] = OrientedElement(eid, inputs, out_at, parent[eid], pj)
            continue
        # bodies
        js = junctions_of.get(eid, [])
        if isinstance(el, Beam):
            if eid in free_roots:
                used = {system._beam_end(el, by_id[j.hinge].at) for j in js}
                out_end = "end" if "end" not in used else "start"
            else:
                out_end = system._beam_end(el, by_id[pj.hinge].at)
            reversed_ = out_end == "start"
            in_at = el.end if reversed_ else el.start
            out_at = el.start if reversed_ else el.end
            in_js = [j for j in js if j != pj]
            if not in_js:
                pending.append((eid, "free", f"Z_{eid},0 (free)", eid, DISP,
                                ("free", eid, 0)))
                inputs.append(InputEnd("free", in_at))
            else:
                j = in_js[0]
                if j in cut_keys:
                    inputs.append(InputEnd("cut", in_at, junction=j, sign=-1))
                else:
                    inputs.append(InputEnd("child", in_at, child=j.hinge, junction=j))
            oriented[eid] = OrientedElement(eid, inputs, out_at, parent[eid], pj,
                                            beam_reversed=reversed_)
            continue
        # rigid body
        if eid in free_roots:
            out_at = el.cm
        else:
            out_at = np.asarray(by_id[pj.hinge].at)
        for j in sorted((j for j in js if j != pj), key=lambda j: (j.hinge, j.end)):
            if j in cut_keys:
                inputs.append(InputEnd("cut", loc_of(eid, j), junction=j, sign=-1))
            else:
                inputs.append(InputEnd("child", loc_of(eid, j), child=j.hinge, junction=j))
        if not inputs:
            pending.append((eid, "free", f"Z_{eid},0 (free)", eid, DISP, ("free", eid, 0)))
            inputs.append(InputEnd("free", el.cm))
        oriented[eid] = OrientedElement(eid, inputs, np.asarray(out_at), parent[eid], pj)

    # root boundaries first, then the rest by element number (as in eq. 6)
    boundaries = []
    offset = 0
    for r in roots:
        kind = "root_free" if r in free_roots else "root_fixed"
        unknown = DISP if r in free_roots else FORCE
        boundaries.append(Boundary(kind, f"Z_{r},0 (root)", r, unknown, offset))
        offset += len(unknown)
    pending.sort(key=lambda t: (t[0], t[1]))
    cut_index = {}
    for key, kind, label, element, unknown, payload in pending:
        b_index = len(boundaries)
        boundaries.append(Boundary(kind, label, element, unknown, offset))
        offset += len(unknown)
        if kind == "cut":
            cut_index[payload] = b_index
        else:
            _, eid, k = payload
            oriented[eid].inputs[k].boundary = b_index
    for oe in oriented.values():
        for ie in oe.inputs:
            if ie.kind == "cut":
                ie.boundary = cut_index[ie.junction]

    # post-order: children before parents, one tree after the other
    order = []
    for r in roots:
        stack = [(r, False)]
        while stack:
            e, done = stack.pop()
            if done:
                order.append(e)
                continue
            stack.append((e, True))
            for ie in oriented[e].inputs:
                if ie.kind == "child":
                    stack.append((ie.child, False))

    rows = []
    for r in roots:
        rows += [f"root {r}: {lab}" for lab in ("X", "Y", "Z", "Tx", "Ty", "Tz",
                                                 "Mx", "My", "Mz", "Qx", "Qy", "Qz")]
    for e in order:
        n_in = len(oriented[e].inputs)
        for k in range(2, n_in + 1):
            rows += [f"H body {e}: I1 = I{k} ({c})" for c in
                     ("X", "Y", "Z", "Tx", "Ty", "Tz")]
    topo = Topology(order, oriented, boundaries, root, cuts, auto_cuts, rows, roots)
    if topo.n_rows != topo.n_unknowns:
        raise ModelError(f"the reduced overall transfer matrix is {topo.n_rows} x "
                         f"{topo.n_unknowns}, not square; check the boundaries "
                         f"{[b.label for b in boundaries]}")
    return topo
