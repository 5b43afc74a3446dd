"""One options schema: the validator, config-file sections, and every relax option through every workflow."""
from __future__ import annotations

import json
from dataclasses import fields

import numpy as np
import pytest

from relax.optimize import RelaxOptions
from relax.optimize.lbfgs import LBFGSOptions
from relax.options import OptionError, from_mapping, specs, split_sections, to_mapping
from relax.workflows.resolved import ResolveOptions
from relax.workflows.runner import ConfigError, RunConfig

from option_values import nondefault


@pytest.mark.parametrize("cls", [RelaxOptions, LBFGSOptions, ResolveOptions], ids=lambda c: c.__name__)
def test_every_field_is_declared_and_round_trips(cls):
    declared = specs(cls)
    assert [f.name for f in fields(cls)] == list(declared)
    values = nondefault(cls)
    obj = from_mapping(cls, values)
    assert to_mapping(obj) == {**to_mapping(cls()), **values}
    assert all(to_mapping(obj)[k] != to_mapping(cls())[k] for k in values)


@pytest.mark.parametrize("name, value, words", [
    ("max_iter", 0, "an integer >= 1"), ("max_iter", 2.5, "an integer"), ("max_iter", True, "an integer"),
    ("gtol", 0.0, "a number > 0 (kappa/R^3)"), ("gtol", float("nan"), "a number > 0"), ("certify", 1, "true or false"),
    ("upkeep_min_angle", 75.0, "<= 60"), ("max_escapes", -1, "an integer >= 0"),
])
def test_bad_values_name_the_option_its_range_and_unit(name, value, words):
    with pytest.raises(OptionError) as e:
        RelaxOptions(**{name: value})
    msg = str(e.value)
    assert msg.startswith(f"relax option {name} must be ") and words in msg and repr(value) in msg
    assert "\n" not in msg


def test_ints_are_accepted_for_floats_and_coerced():
    o = RelaxOptions(gtol=1, max_step=np.float32(0.5), max_iter=np.int64(7))
    assert type(o.gtol) is float and type(o.max_step) is float and type(o.max_iter) is int


def test_unknown_keys_list_the_valid_ones():
    with pytest.raises(OptionError, match=r"unknown \[relax\] options 'a', 'b'; valid: max_iter, gtol, memory"):
        from_mapping(RelaxOptions, {"a": 1, "b": 2})


def test_sections_legacy_keys_and_misplaced_keys():
    sections = {"run": RunConfig, "relax": RelaxOptions}
    doc = {"r": 1.0, "tol": 1e-7, "relax": {"memory": 3}}
    parts = split_sections(doc, sections, "run", legacy={"tol": ("relax", "gtol")})
    assert parts == {"run": {"r": 1.0}, "relax": {"memory": 3, "gtol": 1e-7}}
    with pytest.raises(OptionError, match=r"option 'memory' belongs in the \[relax\] section"):
        split_sections({"memory": 3}, sections, "run")
    with pytest.raises(OptionError, match=r"unknown section \[relaxx\]; valid: run, relax"):
        split_sections({"relaxx": {"memory": 3}}, sections, "run")
    with pytest.raises(OptionError, match="given twice"):
        split_sections({"tol": 1e-7, "relax": {"gtol": 1e-8}}, sections, "run", legacy={"tol": ("relax", "gtol")})


def test_run_config_reads_both_layouts():
    flat = {"out": "x", "r": 1.0, "gamma": 2.0, "shape": "sphere", "max_iter": 7, "tol": 1e-7, "eigenvalues": 5}
    new = {"run": {"out": "x", "r": 1.0, "gamma": 2.0, "shape": "sphere"},
           "relax": {"max_iter": 7, "gtol": 1e-7, "eigenvalues": 5}}
    a, b = RunConfig.from_dict(flat), RunConfig.from_dict(new)
    assert a == b and a.relax == RelaxOptions(max_iter=7, gtol=1e-7, eigenvalues=5)
    assert RunConfig.from_dict(a.as_dict()) == a
    with pytest.raises(ConfigError, match=r"belongs in the \[relax\] section"):
        RunConfig.from_dict({**flat, "memory": 3})


def _toml(d):
    """A small TOML writer for flat tables of scalars (enough for the tests)."""
    def val(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json.dumps(v)
        return repr(v)

    lines = [f"{k} = {val(v)}" for k, v in d.items() if not isinstance(v, dict)]
    for k, v in d.items():
        if isinstance(v, dict):
            lines += ["", f"[{k}]"] + [f"{kk} = {val(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


def test_relax_command_takes_every_relax_option_from_toml_and_records_it(tmp_path):
    from relax.cli.relax_shape import main

    relax = nondefault(RelaxOptions)
    cfg = tmp_path / "run.toml"
    cfg.write_text(_toml({"shape": "icosahedron", "vertices": 642, "r": 0.5, "gamma": 3.0, "render": False,
                          "relax": relax}))
    out = tmp_path / "run"
    assert main(["--config", str(cfg), "--out", str(out), "--quiet"]) == 0
    rec = json.loads((out / "config.json").read_text())
    assert rec["relax"] == to_mapping(from_mapping(RelaxOptions, relax))
    assert set(rec["relax"]) == {f.name for f in fields(RelaxOptions)}
    summary = json.loads((out / "summary.json").read_text())
    assert summary["config"]["relax"] == rec["relax"]
    prov = rec["provenance"]
    assert prov["libraries"]["numpy"] == np.__version__ and prov["threads"]["numba"] >= 1
    assert prov["code"]["package"] is not None
    # check_family was switched on by the non-default values: the icosahedron's change of class into the
    # sphere ends the run there (before certify, off too, would have made it 'stationary')
    assert summary["status"] == "left_family" and "check_family stops here" in summary["message"]


def test_sweep_takes_every_relax_option_from_toml_and_records_it_per_row(tmp_path):
    from relax.cli.sweep import main

    relax = nondefault(RelaxOptions)
    cfg = tmp_path / "sweep.toml"
    cfg.write_text(_toml({"r": "1", "gamma": "2", "upsilon": 0.0, "templates": "sphere", "workers": 1,
                          "resolve": {"vertices": 642, "max_vertices": 2562, "fine": False}, "relax": relax}))
    out = tmp_path / "sweep"
    assert main(["--config", str(cfg), "--out", str(out), "--quiet"]) == 0
    want = to_mapping(from_mapping(RelaxOptions, relax))
    meta = json.loads((out / "sweep.json").read_text())
    assert meta["relax"] == want and meta["resolve"]["fine"] is False
    assert set(meta["overrides"]) == {f"relax.{k}" for k in relax}
    assert meta["overrides"]["relax.max_iter"]["relaxer_default"] == 500
    recs = [json.loads(line) for line in (out / "records.jsonl").read_text().splitlines()]
    assert len(recs) == 1 and recs[0]["relax"] == want and recs[0]["template"] == "sphere"
    assert recs[0]["provenance"]["threads"]["numba"] == 1      # sweep tasks run their kernels on one thread
    from relax.workflows.sweep import read_results

    assert read_results(out / "results.csv")[0]["status"] == "stationary"    # certify was switched off


def test_sweep_records_its_own_iteration_cap_as_an_override(tmp_path):
    from relax.workflows.sweep import SweepConfig, _prepare_folder

    cfg = SweepConfig(out=str(tmp_path / "s"), r="1", gamma="2")
    assert cfg.relax.max_iter == 1000 and RelaxOptions().max_iter == 500
    _prepare_folder(cfg)
    over = json.loads((tmp_path / "s" / "sweep.json").read_text())["overrides"]
    assert list(over) == ["relax.max_iter"] and over["relax.max_iter"]["value"] == 1000
    assert "runaways need room" in over["relax.max_iter"]["why"]


def test_main_job_takes_every_relax_option_from_its_config_and_records_it(tmp_path):
    from relax.options import read_config
    from relax.workflows.reproduce import _record_settings, job_settings, sweep_config
    from relax.workflows.sweep import _prepare_folder

    relax = nondefault(RelaxOptions)
    path = tmp_path / "job.toml"
    path.write_text(_toml({"r": "1,2", "gamma": "0.5", "workers": 1, "max_vertices": 5000, "relax": relax}))
    s = job_settings(read_config(path), quick=True, where=str(path))
    want = to_mapping(from_mapping(RelaxOptions, relax))
    assert to_mapping(s.relax) == want and s.resolve.max_vertices == 5000 and s.r == "1,2"
    _record_settings(tmp_path, s)
    assert json.loads((tmp_path / "settings.json").read_text())["settings"]["relax"] == want
    cfg = sweep_config(s, tmp_path / "sweep", 0.0, s.r, s.gamma)
    _prepare_folder(cfg)
    meta = json.loads((tmp_path / "sweep" / "sweep.json").read_text())
    assert meta["relax"] == want and meta["resolve"]["max_vertices"] == 5000
    with pytest.raises(OptionError, match=r"option 'memory' belongs in the \[relax\] section"):
        job_settings({"memory": 3})


def test_old_sweep_folders_are_still_recognised(tmp_path):
    from relax.workflows.sweep import SweepConfig, SweepError, _prepare_folder

    cfg = SweepConfig(out=str(tmp_path / "s"), r="1", gamma="2", vertices=642, max_vertices=2562)
    folder = tmp_path / "s"
    folder.mkdir()
    old = {"r": [1.0], "gamma": [2.0], "upsilon": 4.0, "pi": 0.0, "vertices": 642, "max_vertices": 2562,
           "target": 0.5, "core": 0.04, "templates": ["sphere", "icosahedron", "platelet"], "max_iter": 1000}
    (folder / "sweep.json").write_text(json.dumps(old))
    _prepare_folder(cfg)     # the same parameters in the layout before 0.3: accepted
    (folder / "sweep.json").write_text(json.dumps({**old, "max_iter": 900}))
    with pytest.raises(SweepError, match="different parameters"):
        _prepare_folder(cfg)
