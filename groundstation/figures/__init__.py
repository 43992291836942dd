"""The paper's figures (matplotlib, Agg backend, files only): sets, evaluations, flights."""
