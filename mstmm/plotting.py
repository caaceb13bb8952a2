"""Pictures of a model: the topology figure and deformed mode shapes (matplotlib, PNG).

Plotting lives here, apart from the solvers; every function takes a result or a system
and writes a file (Agg backend, no screen needed).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mstmm.elements import Beam, Hinge, RigidBody


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _save(fig, path, dpi):
    plt = _plt()
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def _layout(topo):
    """Tree layout: root at the bottom, leaves on top, subtrees side by side."""
    pos = {}
    counter = [0.0]

    def place(eid, depth):
        kids = [ie.child for ie in topo.elements[eid].inputs if ie.kind == "child"]
        if not kids:
            x = counter[0]
            counter[0] += 1.0
        else:
            xs = [place(k, depth + 1) for k in kids]
            x = 0.5 * (min(xs) + max(xs))
        pos[eid] = (x, depth)
        return x

    place(topo.root, 0)
    return pos


def plot_topology(system, path, title=None):
    """Topology figure (cf. waviness paper Fig. 3-4): bodies as circles, hinges as
    arrows in the transfer direction, cuts as dashed red lines, boundaries in red.

    Returns the path written.
    """
    plt = _plt()
    topo = system.topology
    pos = _layout(topo)
    fig, ax = plt.subplots(figsize=(14, 9))
    for eid, (x, y) in pos.items():
        el = system.element(eid)
        oe = topo.elements[eid]
        if oe.parent is not None:
            px, py = pos[oe.parent]
            ax.annotate("", xy=(px, py + 0.12), xytext=(x, y - 0.12),
                        arrowprops=dict(arrowstyle="->", color="0.3", lw=1.0))
        if isinstance(el, Hinge):
            ax.text(x, y, str(eid), ha="center", va="center", fontsize=8,
                    bbox=dict(boxstyle="round,pad=0.2", fc="white", ec="0.5"))
        else:
            fc = "#cfe2f3" if isinstance(el, RigidBody) and el.kind != "flake" else \
                ("#fce5cd" if isinstance(el, Beam) else "#eeeeee")
            ax.text(x, y, str(eid), ha="center", va="center", fontsize=9, weight="bold",
                    bbox=dict(boxstyle="circle,pad=0.35", fc=fc, ec="k"))
        for ie in oe.inputs:
            if ie.kind in ("free", "fixed"):
                ax.text(x, y + 0.45, f"Z{eid},0\n{ie.kind}", ha="center", fontsize=7, color="red")
    for c in topo.cuts:
        (x1, y1), (x2, y2) = pos[c.hinge], pos[c.body]
        ax.plot([x1, x2], [y1, y2], "r--", lw=0.8)
        ax.text(0.5 * (x1 + x2), 0.5 * (y1 + y2), f"cut {c.label}", color="red", fontsize=7)
    rx, ry = pos[topo.root]
    ax.text(rx, ry - 0.5, "ground (0)", ha="center", color="red", fontsize=9)
    ax.set_title(title or f"{system.name}: topology ({len(system.bodies)} bodies, "
                 f"{len(system.hinges)} hinges, {len(topo.cuts)} cuts; "
                 f"U_bar {topo.n_rows} x {topo.n_unknowns})")
    ax.set_axis_off()
    ax.set_ylim(-1, max(p[1] for p in pos.values()) + 1)
    return _save(fig, path, 120)


def _skeleton(system):
    """Line segments of a wireframe: every body's CM to each of its hinge points, beams
    along their axes.  Returns list of (body id, point A, point B)."""
    segs = []
    for h in system.hinges:
        for end in h.between:
            if end == "ground":
                continue
            b = system.element(end)
            if isinstance(b, RigidBody):
                segs.append((b.id, np.asarray(b.cm), np.asarray(h.at)))
    for b in system.bodies:
        if isinstance(b, Beam):
            segs.append((b.id, b.start, b.end))
    for p in system.points:                     # named points hang on their bodies
        b = system.element(p.body)
        if isinstance(b, RigidBody):
            segs.append((b.id, np.asarray(b.cm), np.asarray(p.at)))
    return segs


def plot_mode(shape, path, scale=None, title=None):
    """Deformed 3D wireframe of a mode (grey: undeformed, colour: deformed)."""
    plt = _plt()
    system = shape.system
    segs = _skeleton(system)
    pts = np.array([p for _, a, b in segs for p in (a, b)])
    size = float(np.max(pts.max(0) - pts.min(0))) or 1.0

    def moved(eid, p):
        return p + shape.motion(eid, p)[:3]
    disp = [np.linalg.norm(moved(e, p) - p) for e, a, b in segs for p in (a, b)]
    s = scale if scale is not None else 0.12 * size / (max(disp) or 1.0)
    fig = plt.figure(figsize=(9, 7))
    ax = fig.add_subplot(projection="3d")
    cmap = plt.get_cmap("viridis")
    dmax = max(disp) or 1.0
    for eid, a, b in segs:
        ax.plot(*np.array([a, b]).T, color="0.75", lw=1)
        da, db = shape.motion(eid, a)[:3], shape.motion(eid, b)[:3]
        c = cmap(0.5 * (np.linalg.norm(da) + np.linalg.norm(db)) / dmax)
        ax.plot(*np.array([a + s * da, b + s * db]).T, color=c, lw=2)
    for b in system.bodies:
        if isinstance(b, RigidBody) and b.kind != "flake":
            d = shape.motion(b.id, b.cm)[:3]
            ax.text(*(b.cm + s * d), str(b.id), fontsize=7)
    rng = np.maximum(pts.max(0) - pts.min(0), 0.05 * size)
    ax.set_box_aspect(rng)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    for b in system.bodies:                     # the most-moving body stands out
        if isinstance(b, RigidBody) and b.kind != "flake":
            d = np.linalg.norm(shape.motion(b.id, b.cm)[:3])
            if d > 0.3 * dmax:
                ax.scatter(*(b.cm + s * shape.motion(b.id, b.cm)[:3]), color=cmap(d / dmax),
                           s=40)
    import textwrap
    text = title or f"{system.name}: mode at {shape.frequency_hz:.2f} Hz"
    ax.set_title("\n".join(textwrap.fill(line, 90) for line in text.splitlines()),
                 fontsize=9)
    return _save(fig, path, 110)
