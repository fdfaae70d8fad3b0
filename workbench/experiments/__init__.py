"""experiments: the commands that run sessions and write results: run, bench, figures, the
stability report, kernel rates, video."""
