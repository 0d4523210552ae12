"""Baselines: tree regressors and the flux community's gap-fillers (MDS, persistence)."""
