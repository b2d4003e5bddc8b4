"""The material model: paper defaults, validation, and what its effective parameters do."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from shapely.geometry import box

from pmt_lab.errors import BadInputError
from pmt_lab.morph import morph_bitmap
from pmt_lab.morph.material import MaterialModel, material_from_record
from pmt_lab.morph.mesh import conforming_mesh
from pmt_lab.morph.solver import FilmModel


def test_defaults_are_the_papers_and_every_field_has_unit_and_source() -> None:
    m = MaterialModel()
    assert (m.rod_ratio, m.membrane_ratio, m.swelling, m.thickness) == (0.963, 0.644, 1.70, 0.33)
    assert (m.rod_modulus, m.membrane_modulus) == (770.0, 0.38)
    assert (m.rod_width_factor, m.membrane_relaxation, m.rod_rest_curvature) == (1.0, 1.0, 0.0)
    numeric = [k for k, v in m.model_dump().items() if isinstance(v, float)]
    assert set(MaterialModel.units()) == set(numeric)
    assert set(MaterialModel.sources()) == set(numeric)
    for name, info in MaterialModel.model_fields.items():
        assert info.description, name
        # the class docstring documents every field
        assert f"    {name}\n" in (MaterialModel.__doc__ or ""), name
    assert material_from_record(m.record()) == m


def test_bad_values_name_field_value_and_range() -> None:
    with pytest.raises(BadInputError, match=r"design.json: membrane_relaxation = -1\.0.*>= 0\.01"):
        material_from_record({"membrane_relaxation": -1.0}, "design.json")
    with pytest.raises(BadInputError, match="colour"):
        MaterialModel().with_values(colour=1.0)
    with pytest.raises(BadInputError, match="rod_in_plane_bending"):
        MaterialModel().with_values(rod_in_plane_bending=1.0)


def test_effective_parameters_scale_the_right_moduli() -> None:
    mesh = conforming_mesh(box(0, 0, 4, 3), box(1.5, -1, 2.0, 4), 1.0, 0.8)
    paper = FilmModel(mesh)
    model = FilmModel(mesh, MaterialModel(rod_width_factor=1.5, membrane_relaxation=0.5))
    rod, membrane = mesh.rod, ~mesh.rod
    np.testing.assert_allclose(model.modulus[rod], 1.5 * paper.modulus[rod])
    np.testing.assert_allclose(model.fibre_modulus, 1.5 * paper.fibre_modulus)
    np.testing.assert_allclose(model.modulus[membrane], 0.5 * paper.modulus[membrane])
    # the membrane's bending keeps its modulus, the rods' scales with the width
    np.testing.assert_allclose(model.bending_modulus[membrane], paper.bending_modulus[membrane])
    np.testing.assert_allclose(model.bending_modulus[rod], 1.5 * paper.bending_modulus[rod])
    assert len(paper.bias_hinges) == 0


def test_rest_curvature_term_matches_finite_differences() -> None:
    mesh = conforming_mesh(box(0, 0, 4, 3), box(1.0, -1, 2.5, 4), 1.0, 0.6)
    model = FilmModel(mesh, MaterialModel(rod_rest_curvature=0.3))
    assert len(model.bias_hinges) > 0
    model.set_shrinkage(0.7)
    rng = np.random.default_rng(5)
    x = np.column_stack([0.8 * mesh.vertices, np.zeros(len(mesh.vertices))])
    x += 0.1 * rng.standard_normal(x.shape)
    n = len(x)
    e, g, h = model.derivatives(x)
    assert e == pytest.approx(model.energy(x), rel=1e-12)

    def grad(v: Any) -> Any:
        return model.gradient(v.reshape(n, 3))[1]

    flat = x.reshape(-1)
    g_fd = np.zeros_like(flat)
    for i in range(len(flat)):
        xp, xm = flat.copy(), flat.copy()
        xp[i] += 1e-6
        xm[i] -= 1e-6
        g_fd[i] = (model.energy(xp.reshape(n, 3)) - model.energy(xm.reshape(n, 3))) / 2e-6
    assert np.abs(g_fd - g).max() <= 1e-6 * np.abs(g).max()
    for i in rng.choice(3 * n, 8, replace=False):
        xp, xm = flat.copy(), flat.copy()
        xp[i] += 1e-6
        xm[i] -= 1e-6
        col = (grad(xp) - grad(xm)) / 2e-6
        assert np.abs(col - h[:, i].toarray().ravel()).max() <= 1e-5 * abs(h).max()


def _curl(curvature: float) -> float:
    """Height of a rod strip's ends over its middle after drying, mm."""
    image = np.zeros((60, 400), bool)
    image[27:33, 20:380] = True
    result = morph_bitmap(
        image,
        0.035,
        material=MaterialModel(rod_rest_curvature=curvature),
        outline_mm=[(0.3, 0.5), (13.7, 0.5), (13.7, 1.6), (0.3, 1.6)],
        resolution=0.8,
        bias=0.0,
    )
    assert result.report.converged
    assert result.report.material["rod_rest_curvature"] == curvature
    x, z = result.vertices[:, 0], result.vertices[:, 2]
    span = np.ptp(x)
    return float(z[np.abs(x) > 0.45 * span].mean() - z[np.abs(x) < 0.05 * span].mean())


def test_rest_curvature_curls_a_rod_strip_toward_its_sign() -> None:
    up = _curl(0.02)
    # a 12.9 mm rod at 0.02/mm alone would rise 0.42 mm; the membrane strip resists
    assert 0.1 < up < 0.45
    assert _curl(-0.02) == pytest.approx(-up, rel=1e-6)
    assert abs(_curl(0.0)) < 1e-6
