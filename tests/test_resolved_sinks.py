"""Sinks follow refinement: after a uniform subdivision each sink is re-snapped to the vertex nearest its
nominal direction, so the stretching energy converges to the template's, not to the coarse snapping's."""
import numpy as np
import pytest

from relax.mesh.refine import uniform_refine
from relax.stress import solve_stress
from relax.workflows.resolved import resnap_sinks
from shapes.templates import make_template


@pytest.mark.parametrize("name", ["sphere", "platelet"])
def test_resnapped_sinks_match_a_template_built_at_the_fine_resolution(name):
    coarse = make_template(name, n_vertices=642)
    fine = make_template(name, n_vertices=2562)
    d = coarse.defects
    ur = uniform_refine(coarse.mesh.vertices, coarse.mesh.faces, coarse.defect_vertices)
    dv = resnap_sinks(d, ur.vertices, ur.faces, ur.protected)
    disc, sinks = d.q != 0, d.q == 0
    assert np.array_equal(dv[disc], ur.protected[disc])            # disclinations stay on their vertices
    assert len(np.unique(dv)) == len(dv)
    # each sink now sits nearer its nominal direction than before
    def off(idx):
        p = d.positions[sinks] / np.linalg.norm(d.positions[sinks], axis=1)[:, None]
        w = ur.vertices[idx]
        return np.linalg.norm(w - np.einsum("ij,ij->i", w, p)[:, None] * p, axis=1)
    assert np.all(off(dv[sinks]) <= off(ur.protected[sinks]) + 1e-12)
    es_kept = solve_stress(ur.vertices, ur.faces, d, ur.protected).energy
    es_resnapped = solve_stress(ur.vertices, ur.faces, d, dv).energy
    es_fine = solve_stress(fine.mesh.vertices, fine.mesh.faces, fine.defects, fine.defect_vertices).energy
    if name == "sphere":   # 0.0074 kept on the coarse vertices, 0.0044 for the 2562-vertex template
        assert abs(es_resnapped - es_fine) < 0.5 * abs(es_kept - es_fine)
        assert es_resnapped == pytest.approx(es_fine, rel=0.2)
    else:   # the platelet's flat hexagons have no centre vertex: its sinks move from 0.28 R to 0.14 R off
        assert off(dv[sinks]).max() < 0.6 * off(ur.protected[sinks]).max()
