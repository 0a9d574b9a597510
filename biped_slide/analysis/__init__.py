"""Results of runs: log columns, metrics, figures, video and the report."""
