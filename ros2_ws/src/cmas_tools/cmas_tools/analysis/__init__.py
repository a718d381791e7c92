"""Analysis of runs: metrics, run metrics, the report, the replay check, the offline simulation."""
