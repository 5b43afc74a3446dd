"""Publication figures log nothing about fonts (no 'Substituting symbol E from STIXNonUnicode')."""
import numpy as np

from relax import phase
from relax.phase.fit import transition_tensions
from relax.tables import paper_table
from relax.viz.plots import plot_critical_sizes, plot_delta_gamma, plot_phase_diagram, save_figure


def test_figures_need_no_fallback_font(tmp_path, caplog):
    table = paper_table()
    R = np.geomspace(1.0, 30.0, 20)
    tt = transition_tensions(table, R, Y_mN_per_m=4.4, H0_inv_nm=58.0, kappa_kT=1e3, drho_g_per_cm3=0.25)
    with caplog.at_level("DEBUG", logger="matplotlib"):
        figs = [plot_phase_diagram(phase.phase_diagram(table, 4.0, (0.0, 1e-8), n_r=40, n_gamma=30)),
                plot_critical_sizes(phase.critical_sizes(table, (0.33, 0.056), (0.0, 1e-8))),
                plot_delta_gamma(R, tt["delta"], label="$Y$ = 4.4 mN/m, $H_0^{-1}$ = 58 nm")]
        for k, fig in enumerate(figs):
            save_figure(fig, tmp_path / f"f{k}.png")
            save_figure(fig, tmp_path / f"f{k}.pdf")
    assert not [r.getMessage() for r in caplog.records if "Substitut" in r.getMessage()]
    assert all((tmp_path / f"f{k}.png").stat().st_size > 1000 for k in range(3))
