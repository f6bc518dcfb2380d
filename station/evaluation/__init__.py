"""Headless batch evaluation: seeded episodes over methods and occlusion levels.

``runner.run_batch(EvaluationConfig, out_dir)`` runs ``episode_fn(config, seed) -> dict`` (a pure
function, by default ``station.tasks.single:run_episode``) in spawned worker processes (or as Ray
tasks: ``ray_backend``), appends one JSON line per finished episode to ``DIR/episodes.jsonl``
and resumes where a previous run stopped; ``report.write_report(DIR)`` builds ``summary.json``,
the summary table and the plots. Modules stay import-light (no pydrake/torch) so workers start fast.
"""
