"""The small L-BFGS: known minima, bounds, and exact resume from its state."""
import numpy as np
import pytest

from relax.optimize.lbfgs import LBFGSOptions, LBFGSState, converged, lbfgs_step, new_state


def rosenbrock(x):
    f = np.sum(100 * (x[1:] - x[:-1] ** 2) ** 2 + (1 - x[:-1]) ** 2)
    g = np.zeros_like(x)
    g[:-1] = -400 * x[:-1] * (x[1:] - x[:-1] ** 2) - 2 * (1 - x[:-1])
    g[1:] += 200 * (x[1:] - x[:-1] ** 2)
    return f, g


def run(fun, x0, opts, n=5000, project=None, free_mask=None, state=None):
    st = new_state(fun, x0) if state is None else state
    while st.nit < n:
        gn = np.abs(np.where(free_mask(st.x, st.g), st.g, 0) if free_mask else st.g).max()
        if converged(st, opts, gn) is not None:
            break
        if not lbfgs_step(fun, st, opts, project=project, free_mask=free_mask):
            break
    return st


def test_rosenbrock_minimum():
    opts = LBFGSOptions(gtol=1e-9, ftol=1e-30, max_step=1.0)
    st = run(rosenbrock, np.array([-1.2, 1.0, -0.5, 0.8]), opts)
    assert np.allclose(st.x, 1.0, atol=1e-6)
    assert st.f < 1e-12


def test_bound_constrained_quadratic():
    # minimise |x - c|^2 subject to x <= 0.5: solution min(c, 0.5)
    c = np.array([1.0, -2.0, 0.3, 2.0])
    fun = lambda x: (float(np.sum((x - c) ** 2)), 2 * (x - c))
    project = lambda x: np.minimum(x, 0.5)
    free = lambda x, g: ~((x >= 0.5 - 1e-12) & (g < 0))
    st = run(fun, np.zeros(4), LBFGSOptions(gtol=1e-10, ftol=1e-30, max_step=1.0), project=project, free_mask=free)
    assert np.allclose(st.x, np.minimum(c, 0.5), atol=1e-8)


def test_resume_from_saved_state_is_exact():
    rng = np.random.default_rng(3)
    x0 = rng.standard_normal(6)
    opts = LBFGSOptions(gtol=1e-12, ftol=1e-30, max_step=1.0)
    full = run(rosenbrock, x0, opts, n=40)
    half = run(rosenbrock, x0, opts, n=17)
    restored = LBFGSState.from_arrays({k: np.array(v) for k, v in half.to_arrays().items()})
    resumed = run(rosenbrock, None, opts, n=40, state=restored)
    assert resumed.nit == full.nit
    assert np.array_equal(resumed.x, full.x)


def test_bad_options():
    with pytest.raises(ValueError, match="memory"):
        LBFGSOptions(memory=0)
    with pytest.raises(ValueError, match="gtol"):
        LBFGSOptions(gtol=float("nan"))
    with pytest.raises(ValueError, match="not finite"):
        new_state(lambda x: (np.nan, x), np.zeros(2))
