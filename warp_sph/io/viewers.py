"""Viewer files of a run file: XDMF (referencing the HDF5 data, read by ParaView/VTK's XdmfReader: walls
and particles) and VTU (through meshio)."""

from __future__ import annotations

import os

import h5py
import numpy as np

from .atomic import VIEWER_ONLY, atomic_path, pvd_path, write_text_atomic, xdmf_path


def _viewer_steps(f) -> list:
    """(time, group path, group) of what a viewer shows: the snapshots, else the final fields."""
    snaps = f.get("snapshots")
    steps = [(float(g.attrs["time"]), f"/snapshots/{k}", g) for k, g in sorted(snaps.items())] if snaps else []
    if not steps and "final" in f:
        steps = [(float(f.attrs.get("time", 0.0)), "/final", f["final"])]
    return [s for s in steps if "position3" in s[2]]


def _data_item(base: str, path: str, d) -> str:
    kind = "Int" if np.issubdtype(d.dtype, np.integer) else "Float"
    dims = " ".join(str(n) for n in d.shape)
    return (f'<DataItem DataType="{kind}" Precision="{d.dtype.itemsize}" Dimensions="{dims}" Format="HDF">'
            f'{base}:{path}</DataItem>')


def _xdmf_grid(name: str, base: str, gpath: str, g, t: float | None) -> list:
    n = g["position3"].shape[0]
    parts = [f'<Grid Name="{name}" GridType="Uniform">']
    if t is not None:
        parts.append(f'<Time Value="{t!r}"/>')
    parts.append(f'<Topology TopologyType="Polyvertex" NumberOfElements="{n}" NodesPerElement="1">'
                 f'{_data_item(base, gpath + "/vertices", g["vertices"])}</Topology>')
    parts.append(f'<Geometry GeometryType="XYZ">{_data_item(base, gpath + "/position3", g["position3"])}</Geometry>')
    parts.append(f'<Attribute Name="position" AttributeType="Vector" Center="Node">'
                 f'{_data_item(base, gpath + "/position3", g["position3"])}</Attribute>')
    for fname, d in g.items():
        if fname in VIEWER_ONLY or fname == "x" or fname.endswith("_xyz") or not isinstance(d, h5py.Dataset):
            continue
        if d.ndim == 1 and d.shape[0] == n:
            parts.append(f'<Attribute Name="{fname}" AttributeType="Scalar" Center="Node">'
                         f'{_data_item(base, f"{gpath}/{fname}", d)}</Attribute>')
        elif f"{fname}_xyz" in g:
            parts.append(f'<Attribute Name="{fname}" AttributeType="Vector" Center="Node">'
                         f'{_data_item(base, f"{gpath}/{fname}_xyz", g[fname + "_xyz"])}</Attribute>')
    parts.append("</Grid>")
    return parts


def write_xdmf(h5path: str, source: str | None = None) -> str:
    """`<h5path without .h5>.xdmf`: a temporal collection of point clouds generated from the groups the HDF5
    file holds (`source`: the file to read them from, e.g. the working file about to be renamed to h5path), so
    that it never points at a group the file does not have. Wall particles are a static grid of their own."""
    base = os.path.basename(h5path)
    parts = ['<?xml version="1.0"?>', '<Xdmf Version="3.0">', "<Domain>"]
    with h5py.File(source or h5path, "r") as f:
        if "walls" in f and "position3" in f["walls"]:
            parts.append('<Grid Name="walls" GridType="Collection" CollectionType="Spatial">')
            parts += _xdmf_grid("walls", base, "/walls", f["walls"], None)
            parts.append("</Grid>")
        parts.append('<Grid Name="particles" GridType="Collection" CollectionType="Temporal">')
        for k, (t, gpath, g) in enumerate(_viewer_steps(f)):
            parts += _xdmf_grid(f"step{k}", base, gpath, g, t)
        parts.append("</Grid>")
    parts += ["</Domain>", "</Xdmf>"]
    return write_text_atomic(xdmf_path(h5path), "\n".join(parts) + "\n")


def _vtu_point_data(g) -> dict:
    n = g["position3"].shape[0]
    out = {"position": g["position3"][()]}
    for fname, d in g.items():
        if fname in VIEWER_ONLY or fname == "x" or fname.endswith("_xyz") or not isinstance(d, h5py.Dataset):
            continue
        if d.ndim == 1 and d.shape[0] == n:
            out[fname] = d[()]
        elif f"{fname}_xyz" in g:
            out[fname] = g[f"{fname}_xyz"][()]
    return out


def write_vtu(h5path: str, source: str | None = None) -> str:
    """One .vtu file per output time (walls: one more, static) through meshio, and the ``.pvd`` series that
    ParaView opens. Returns the .pvd path."""
    import meshio

    stem = os.path.splitext(os.fspath(h5path))[0]
    entries = []

    def write(g, fname):
        pts = g["position3"][()]
        mesh = meshio.Mesh(pts, [("vertex", np.arange(len(pts), dtype=np.int64)[:, None])],
                           point_data=_vtu_point_data(g))
        target = f"{stem}_{fname}.vtu"
        with atomic_path(target) as tmp:
            meshio.write(tmp, mesh, file_format="vtu")
        return os.path.basename(target)

    with h5py.File(source or h5path, "r") as f:
        steps = _viewer_steps(f)
        walls = write(f["walls"], "walls") if "walls" in f and "position3" in f["walls"] else None
        for k, (t, _gpath, g) in enumerate(steps):
            entries.append((t, 0, write(g, f"{k:06d}")))
            if walls:
                entries.append((t, 1, walls))
    lines = ['<?xml version="1.0"?>', '<VTKFile type="Collection" version="0.1">', "<Collection>"]
    lines += [f'<DataSet timestep="{t!r}" part="{part}" file="{fn}"/>' for t, part, fn in entries]
    lines += ["</Collection>", "</VTKFile>"]
    return write_text_atomic(pvd_path(h5path), "\n".join(lines) + "\n")
