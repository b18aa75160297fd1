"""Trajectory forecasting (issue 24): cases as the INTERPRET single-agent track cuts them
(:mod:`sgpred.forecast.cases`, the ``cases`` stage in :mod:`sgpred.forecast.stage`), the published
metrics (:mod:`sgpred.forecast.metrics`), the baselines (:mod:`sgpred.forecast.baselines`), the report
and the submission file. See docs/forecasting.md."""
