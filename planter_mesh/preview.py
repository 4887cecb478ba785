"""A PNG preview of a planter: a shaded 3-D view of the two valves pulled apart, and the two principal sections
(y = 0: the beak profile across the split plane; x = 0: along the hinge) with the seated plug."""

from __future__ import annotations

import io

import numpy as np

_MAX_DRAWN = 20000


def render(planter, title: str = "") -> bytes:
    """PNG bytes (rendered in memory so a failed render leaves no file behind)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    shape = planter.shape
    g = shape.geometry
    valves = planter.valves
    note = ""
    if planter.body.n_triangles > _MAX_DRAWN:
        # matplotlib draws ~10k polygons a second; a fine DEM mesh is drawn from a coarser copy of the geometry.
        from planter_mesh.mesh import Resolution, build

        valves = build(shape, Resolution.make(max_edge_mm=10.0)).valves
        note = " (drawn at --max-edge 10)"
    fig = plt.figure(figsize=(11, 4.6), dpi=90)
    ax3 = fig.add_subplot(1, 3, 1, projection="3d")
    light = np.array([0.4, -0.6, 0.7])
    light /= np.linalg.norm(light)
    for mesh, colour, dx in zip(valves.values(), ((0.55, 0.62, 0.75), (0.75, 0.62, 0.5)),
                                        (40.0, -40.0), strict=True):
        tri = mesh.vertices[mesh.faces] + np.array([dx, 0.0, 0.0])
        nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-300)
        shade = 0.35 + 0.65 * np.clip(nrm @ light, 0, 1)
        ax3.add_collection3d(Poly3DCollection(tri, facecolors=np.outer(shade, colour), edgecolor="none",
                                              linewidth=0))
    half = max(g.width_x_mm / 2 + 40, g.height_mm / 2)
    ax3.set_xlim(-half, half)
    ax3.set_ylim(-half, half)
    ax3.set_zlim(0, 2 * half)
    ax3.set_box_aspect((1, 1, 1))
    ax3.view_init(elev=14, azim=-75)
    ax3.set_xlabel("x [mm]")
    ax3.set_ylabel("y [mm]")
    ax3.set_zlabel("z [mm]")
    ax3.set_title("valves A (x>0) and B, pulled apart" + note, fontsize=9)

    plug = shape.plug
    for k, (axis, out, inn, width) in enumerate((("x", shape.x_outer, shape.x_inner, g.width_x_mm),
                                                 ("y", shape.y_outer, shape.y_inner, g.width_y_mm))):
        ax = fig.add_subplot(1, 3, 2 + k)
        zo, zi = shape.z_outer, shape.z_inner
        # The wall polygon of one side, mirrored: outer up to the rim, inner back down to the floor.
        for sgn in (1, -1):
            px = np.concatenate([sgn * out, sgn * inn[::-1], [0.0]])
            pz = np.concatenate([zo, zi[::-1], [zi[0]]])
            ax.fill(px, pz, color="0.55", lw=0)
        ax.fill([-inn[0], inn[0], 0], [zi[0], zi[0], 0], color="0.55", lw=0)
        rb, rt = g.plug_bottom_diameter_mm / 2, g.plug_top_diameter_mm / 2
        ax.plot([-rb, rb, rt, -rt, -rb], [plug.bottom_z_mm, plug.bottom_z_mm, plug.top_z_mm, plug.top_z_mm,
                                          plug.bottom_z_mm], color="tab:green", lw=1.2, label="plug at its seat")
        if plug.waist_z_mm is not None:
            ax.axhline(plug.waist_z_mm, color="tab:red", lw=0.8, ls="--", label="cavity waist")
        ax.axhline(shape.z_junction, color="0.3", lw=0.6, ls=":", label="profile peak")
        ax.set_aspect("equal")
        ax.set_xlim(-width / 2 - 8, width / 2 + 8)
        ax.set_ylim(-5, g.height_mm + 5)
        ax.set_xlabel(f"{axis} [mm]")
        ax.set_ylabel("z [mm]")
        ax.set_title(("section y = 0 (across the split)" if axis == "x" else "section x = 0 (along the hinge)"),
                     fontsize=9)
        if k == 1:
            ax.legend(fontsize=7, loc="lower right")
    fig.suptitle(title or f"{planter.mass_kg:.3f} kg, {planter.body.n_triangles} triangles", fontsize=10)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return buf.getvalue()
