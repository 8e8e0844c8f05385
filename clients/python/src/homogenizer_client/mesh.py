"""meshio in and out: a job from a tetrahedral meshio mesh (what Blender,
Houdini or Gmsh scripts have at hand), and a result as a meshio mesh of the
coarse tets with the fitted tensors as cell data (to write as .vtu, .xdmf,
... or to read back into the DCC).

meshio and numpy are imported here only: the client itself needs neither.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, Dict, Mapping, Optional, Sequence, Tuple, Union

if TYPE_CHECKING:  # pragma: no cover
    import meshio

Json = Dict[str, Any]
Vec3 = Sequence[float]


def _tets(mesh: "meshio.Mesh", what: str) -> Tuple[Any, Any]:
    """The points and the linear tets of a mesh (other cell blocks, e.g. a
    Gmsh mesh's boundary triangles, are ignored), and for each tet the
    index of its block and row, so cell data can follow."""
    import numpy as np

    blocks = [(i, b.data) for i, b in enumerate(mesh.cells) if b.type == "tetra"]
    if not blocks:
        others = sorted({b.type for b in mesh.cells})
        hint = " (quadratic tets: convert to linear ones first)" if "tetra10" in others else ""
        raise ValueError(f"{what}: no 'tetra' cells (the mesh has {others or 'no cells'}){hint}")
    points = np.asarray(mesh.points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"{what}: points must be 3-D (shape is {points.shape})")
    return points, blocks


def _positive(points: Any, tets: Any) -> Any:
    """Tets with two vertices swapped where det[x1-x0, x2-x0, x3-x0] < 0 (the
    job requires positive orientation)."""
    import numpy as np

    p = points[tets]
    det = np.einsum("ij,ij->i", np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), p[:, 3] - p[:, 0])
    out = tets.copy()
    flip = det < 0
    out[flip, 2], out[flip, 3] = tets[flip, 3], tets[flip, 2]
    return out


def _mesh_json(mesh: "meshio.Mesh", what: str, orient: bool) -> Tuple[Json, Any, Any]:
    import numpy as np

    points, blocks = _tets(mesh, what)
    tets = np.concatenate([np.asarray(data, dtype=np.int64) for _, data in blocks])
    if orient:
        tets = _positive(points, tets)
    return {"vertices": points.tolist(), "tets": tets.tolist()}, points, blocks


def job_from_meshio(
    mesh: "meshio.Mesh",
    materials: Sequence[Mapping[str, float]],
    *,
    element_materials: Union[Sequence[int], str, None] = None,
    group_materials: Optional[Mapping[Any, int]] = None,
    coarse_grid: Optional[Sequence[int]] = None,
    coarse_mesh: Optional["meshio.Mesh"] = None,
    fixed_vertices: Optional[Sequence[int]] = None,
    fixed_box: Optional[Tuple[Vec3, Vec3]] = None,
    method: Optional[Mapping[str, Any]] = None,
    orient: bool = False,
) -> Json:
    """A job (the JSON of README "The job") from a meshio mesh's linear tets.

    ``materials``: ``[{"youngs_modulus": Pa, "poisson_ratio": nu, "density": kg/m3}, ...]``.
    ``element_materials``: one index into ``materials`` per tet, or the
    name of an integer cell-data field (e.g. ``"gmsh:physical"``), mapped
    through ``group_materials`` ({field value: material index}) when given.
    Omitted with one material. Exactly one of ``coarse_grid`` (cells along
    x, y, z over the fine bounding box) and ``coarse_mesh``. ``fixed_vertices``
    (0-based) or ``fixed_box`` ((min xyz, max xyz), inclusive), or neither
    (free-floating). ``orient``: swap two vertices of negatively oriented
    tets instead of letting the server refuse them.
    """
    import numpy as np

    if (coarse_grid is None) == (coarse_mesh is None):
        raise ValueError("give exactly one of coarse_grid and coarse_mesh")
    if fixed_vertices is not None and fixed_box is not None:
        raise ValueError("give at most one of fixed_vertices and fixed_box")
    if not materials:
        raise ValueError("materials: at least one material")
    fine, _, blocks = _mesh_json(mesh, "fine mesh", orient)
    fine["materials"] = [dict(m) for m in materials]
    if isinstance(element_materials, str):
        name = element_materials
        if name not in mesh.cell_data:
            raise ValueError(f"element_materials: no cell data '{name}' (the mesh has {sorted(mesh.cell_data)})")
        values = np.concatenate([np.asarray(mesh.cell_data[name][i]).reshape(-1) for i, _ in blocks])
        if group_materials is not None:
            unknown = sorted({int(v) for v in values} - {int(k) for k in group_materials})
            if unknown:
                raise ValueError(f"element_materials: cell data '{name}' values {unknown[:10]} are not in group_materials")
            mapping = {int(k): int(v) for k, v in group_materials.items()}
            values = np.array([mapping[int(v)] for v in values])
        fine["element_materials"] = [int(v) for v in values]
    elif element_materials is not None:
        fine["element_materials"] = [int(v) for v in element_materials]
    job: Json = {"fine_mesh": fine}
    if coarse_grid is not None:
        cells = [int(c) for c in coarse_grid]
        if len(cells) != 3:
            raise ValueError(f"coarse_grid: three cell counts (got {cells})")
        job["coarse_grid"] = {"cells": cells}
    else:
        job["coarse_mesh"] = _mesh_json(coarse_mesh, "coarse mesh", orient)[0]
    if fixed_vertices is not None:
        job["fixed"] = {"vertices": [int(v) for v in fixed_vertices]}
    elif fixed_box is not None:
        lo, hi = fixed_box
        job["fixed"] = {"box": {"min": [float(x) for x in lo], "max": [float(x) for x in hi]}}
    if method is not None:
        job["method"] = dict(method)
    return job


def result_to_meshio(result: Mapping[str, Any]) -> "meshio.Mesh":
    """The result's coarse mesh with its tensors as cell data, named as
    `homogenizer export --vtk` names them (one ParaView state fits both):

    - ``elasticity``: each tet's 6x6 Voigt tensor ([xx, yy, zz, yz, xz, xy],
      engineering shear, Pa) flattened row-major to 36 components (VTK cell
      arrays are vectors; ``.reshape(-1, 6, 6)`` gives the matrices back);
    - ``C11``, ``C12``, ..., ``C66``: its 21 upper-triangle entries as scalars;
    - ``density`` (kg/m3) and ``fit_residual`` (the fit's relative residual,
      -1 where the method reports none).
    """
    import meshio
    import numpy as np

    coarse = result["coarse_mesh"]
    elements = result["elements"]
    tets = np.asarray(coarse["tets"], dtype=np.int64).reshape(-1, 4)
    if len(elements) != len(tets):
        raise ValueError(f"result: {len(elements)} elements for {len(tets)} coarse tets")
    C = np.asarray([e["elasticity"] for e in elements], dtype=float).reshape(len(elements), 6, 6)
    cell_data = {"elasticity": [C.reshape(len(elements), 36)]}
    for i in range(6):
        for j in range(i, 6):
            cell_data[f"C{i + 1}{j + 1}"] = [C[:, i, j].copy()]
    cell_data["density"] = [np.asarray([e["density"] for e in elements], dtype=float)]
    residuals = [(e.get("fit") or {}).get("relative_residual") for e in elements]
    cell_data["fit_residual"] = [np.asarray([-1.0 if r is None else r for r in residuals], dtype=float)]
    return meshio.Mesh(
        np.asarray(coarse["vertices"], dtype=float).reshape(-1, 3),
        [("tetra", tets)],
        cell_data=cell_data,
    )
