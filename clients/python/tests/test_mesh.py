"""job_from_meshio / result_to_meshio, and the whole pipeline through them."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import TOKEN, need
from homogenizer_client import Client, job_from_meshio, result_to_meshio

meshio = need("meshio")


def fine_meshio(tiny_job) -> "meshio.Mesh":
    fine = tiny_job["fine_mesh"]
    tets = np.asarray(fine["tets"])
    # a boundary-triangle block too, as Gmsh writes: it must be ignored
    return meshio.Mesh(
        np.asarray(fine["vertices"]),
        [("triangle", tets[:5, :3]), ("tetra", tets)],
        cell_data={"region": [np.zeros(5, dtype=int), np.arange(len(tets)) % 2]},
    )


def test_meshio_mesh_in_meshio_mesh_out(server, tiny_job, tmp_path):
    mesh = fine_meshio(tiny_job)
    soft = {"youngs_modulus": 1e5, "poisson_ratio": 0.4, "density": 1000.0}
    stiff = {"youngs_modulus": 1e7, "poisson_ratio": 0.3, "density": 2000.0}
    job = job_from_meshio(
        mesh,
        [soft, stiff],
        element_materials="region",
        coarse_grid=tiny_job["coarse_grid"]["cells"],
        fixed_vertices=tiny_job["fixed"]["vertices"],
        method={"modes": 4},
    )
    assert job["fine_mesh"]["tets"] == tiny_job["fine_mesh"]["tets"]
    assert job["fine_mesh"]["element_materials"][:4] == [0, 1, 0, 1]
    with Client(server.url, token=TOKEN) as api:
        result = api.submit(job)
    coarse = result_to_meshio(result)
    n = len(result["coarse_mesh"]["tets"])
    assert coarse.cells[0].type == "tetra" and len(coarse.cells[0].data) == n
    C = coarse.cell_data["elasticity"][0].reshape(n, 6, 6)
    assert np.allclose(C, np.transpose(C, (0, 2, 1)))
    assert np.all(np.linalg.eigvalsh(C) > 0), "every fitted tensor is SPD"
    # the mix of 1e5 and 1e7 Pa lies between them
    assert 1e4 < np.median(C[:, 0, 0]) < 1e8
    assert np.array_equal(coarse.cell_data["C23"][0], C[:, 1, 2])
    assert np.all(coarse.cell_data["fit_residual"][0] >= 0)
    rho = coarse.cell_data["density"][0]
    assert np.all((rho > 900) & (rho < 2100))
    # and it writes and reads back as VTU, the tensors intact
    path = tmp_path / "coarse.vtu"
    meshio.write(path, coarse)
    back = meshio.read(path)
    assert np.allclose(back.cell_data["elasticity"][0], coarse.cell_data["elasticity"][0])


def test_group_materials_map_cell_data_values(tiny_job):
    mesh = fine_meshio(tiny_job)
    mat = {"youngs_modulus": 1e6, "poisson_ratio": 0.4, "density": 1000.0}
    job = job_from_meshio(mesh, [mat, mat], element_materials="region", group_materials={0: 1, 1: 0}, coarse_grid=[1, 1, 2])
    assert job["fine_mesh"]["element_materials"][:3] == [1, 0, 1]
    with pytest.raises(ValueError, match=r"values \[1\] are not in group_materials"):
        job_from_meshio(mesh, [mat], element_materials="region", group_materials={0: 0}, coarse_grid=[1, 1, 2])


def test_orient_swaps_inverted_tets():
    points = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float)
    mesh = meshio.Mesh(points, [("tetra", np.array([[0, 2, 1, 3]]))])
    mat = [{"youngs_modulus": 1e6, "poisson_ratio": 0.4, "density": 1000.0}]
    assert job_from_meshio(mesh, mat, coarse_grid=[1, 1, 1])["fine_mesh"]["tets"] == [[0, 2, 1, 3]]
    assert job_from_meshio(mesh, mat, coarse_grid=[1, 1, 1], orient=True)["fine_mesh"]["tets"] == [[0, 2, 3, 1]]


def test_bad_meshes_are_clear_errors():
    mat = [{"youngs_modulus": 1e6, "poisson_ratio": 0.4, "density": 1000.0}]
    surface = meshio.Mesh(np.eye(3), [("triangle", np.array([[0, 1, 2]]))])
    with pytest.raises(ValueError, match="no 'tetra' cells"):
        job_from_meshio(surface, mat, coarse_grid=[1, 1, 1])
    tet = meshio.Mesh(np.eye(4)[:, :3], [("tetra", np.array([[0, 1, 2, 3]]))])
    with pytest.raises(ValueError, match="exactly one of coarse_grid and coarse_mesh"):
        job_from_meshio(tet, mat)
    with pytest.raises(ValueError, match="no cell data 'gmsh:physical'"):
        job_from_meshio(tet, mat, element_materials="gmsh:physical", coarse_grid=[1, 1, 1])
