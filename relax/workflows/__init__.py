"""Layer 6: workflows that orchestrate the layers below.

- :mod:`.runner` — one free-shape relaxation run (config, checkpoints, snapshots, summary)
- :mod:`.sweep` and :mod:`.report` — the validation sweep and its report (analysis.json, figures, report.md);
  :mod:`.prose` — the report's text from the analysis
- :mod:`.reproduce` — the main job (every figure, the relaxations, a sweep, one report);
  :mod:`.job_analysis` and :mod:`.job_prose` — its analysis.json and its report's text
- :mod:`.evolver` — the Surface Evolver comparison
- :mod:`.cli` — argparse options shared by the scripts
"""
