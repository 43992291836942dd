"""Figures (matplotlib, Agg backend): the paper's figures for sets, evaluations and flights."""
