"""XDMF side file, so ParaView (Xdmf3 reader) opens the snapshots as points with their fields.

A temporal collection of one Polyvertex grid per frame; every DataItem is a HyperSlab of the
H5MD `value` arrays (no copy), named relative to the .xmf file. 2-component vectors are given
as scalar components (velocity_x, velocity_y), which every XDMF reader handles.
"""
from __future__ import annotations

import os
from pathlib import Path

# attribute name -> (H5MD element, component or None)
ATTRIBUTES = {"velocity_x": ("velocity", 0), "velocity_y": ("velocity", 1), "spin": ("spin", None),
              "angle": ("angle", None), "radius": ("radius", None), "id": ("id", None)}
GRAINS = "particles/grains"


def _slab(h5name: str, element: str, frame: int, n_frames: int, n: int, component: int | None,
          number_type: str = "Float") -> str:
    """HyperSlab of frame `frame`: a (start, stride, count) block, then the whole source array.
    component None: a scalar element [frame][n]; "all": both columns of [frame][n][2]."""
    if component is None:
        dims, src, start, count = f"{n}", f"{n_frames} {n}", f"{frame} 0", f"1 {n}"
    elif component == "all":
        dims, src, start, count = f"{n} 2", f"{n_frames} {n} 2", f"{frame} 0 0", f"1 {n} 2"
    else:
        dims, src, start, count = f"{n}", f"{n_frames} {n} 2", f"{frame} 0 {component}", f"1 {n} 1"
    rank = len(src.split())
    stride = " ".join(["1"] * rank)
    return (f'<DataItem ItemType="HyperSlab" Dimensions="{dims}" Type="HyperSlab">'
            f'<DataItem Dimensions="3 {rank}" Format="XML">{start} {stride} {count}</DataItem>'
            f'<DataItem Dimensions="{src}" NumberType="{number_type}" Precision="8" '
            f'Format="HDF">{h5name}:/{GRAINS}/{element}/value</DataItem></DataItem>')


def xdmf_text(h5name: str, frames: list[tuple[int, float]], n: int) -> str:
    nf = len(frames)
    out = ['<?xml version="1.0" ?>', '<!DOCTYPE Xdmf SYSTEM "Xdmf.dtd" []>', '<Xdmf Version="3.0">',
           "<Domain>", '<Grid Name="grains" GridType="Collection" CollectionType="Temporal">']
    for k, (step, t) in enumerate(frames):
        out.append(f'<Grid Name="step {step}" GridType="Uniform">')
        out.append(f'<Time Value="{t!r}"/>')
        out.append(f'<Topology TopologyType="Polyvertex" NumberOfElements="{n}" NodesPerElement="1"/>')
        out.append(f'<Geometry GeometryType="XY">{_slab(h5name, "position", k, nf, n, "all")}</Geometry>')
        for name, (element, comp) in ATTRIBUTES.items():
            kind = "Int" if element == "id" else "Float"
            out.append(f'<Attribute Name="{name}" AttributeType="Scalar" Center="Node">'
                       f'{_slab(h5name, element, k, nf, n, comp, kind)}</Attribute>')
        out.append("</Grid>")
    out += ["</Grid>", "</Domain>", "</Xdmf>", ""]
    return "\n".join(out)


def write_xdmf(h5_path: Path, frames: list[tuple[int, float]], n: int, text: str | None = None) -> Path:
    """Write NAME.xmf next to NAME.h5 (rank 0; replaced atomically, so it is never half
    written); `text`: its xdmf_text, if already made. A failed write (full disk) raises
    collective.WriteFailed naming the file, and leaves the previous NAME.xmf."""
    from .collective import writing
    h5_path = Path(h5_path)
    xmf = h5_path.with_suffix(".xmf")
    tmp = xmf.with_name(xmf.name + ".tmp")
    with writing(xmf):
        try:
            tmp.write_text(xdmf_text(h5_path.name, frames, n) if text is None else text)
        except OSError:
            tmp.unlink(missing_ok=True)  # (frees what the partial copy took)
            raise
        os.replace(tmp, xmf)
    return xmf
