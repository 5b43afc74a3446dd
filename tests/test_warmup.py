"""The kernel warm-up side process of the main job (relax.workflows.warmup)."""
import logging

from relax.workflows import warmup
from relax.workflows.sweep import SweepConfig, grid_tasks, run_task


def test_warmup_tasks_are_sweep_tasks_and_walk_the_certified_path():
    """Same keys as a sweep's tasks; the sphere task (no stretching here, to stay quick) reaches a
    certified minimum on the refined level, so every stage of a worker's task has run."""
    tasks = warmup.warmup_tasks(0.0, 0.0, 2562)
    keys = set(grid_tasks(SweepConfig(out="unused", r="1", gamma="1", templates="sphere"))[0])
    assert all(set(t) == keys for t in tasks)
    assert [t["template"] for t in tasks] == ["sphere", "platelet"]
    out = run_task(tasks[0])
    assert out["row"]["status"] == "minimum"
    assert out["row"]["vertices_fine"] == 2562 and out["row"]["lambda_min"] > 0


def test_failed_warmup_is_logged_not_raised(caplog):
    bad = dict(warmup.warmup_tasks(0.0)[0], template="no-such-template")
    h = warmup.start([bad])
    with caplog.at_level(logging.WARNING):
        info = warmup.finish(h, timeout=120)
    assert info["ok"] is False and info["seconds"] >= info["waited"] >= 0
    assert "warm-up failed" in caplog.text


def test_finish_without_a_process_is_none():
    assert warmup.finish(None) is None
