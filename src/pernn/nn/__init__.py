"""Blocks, physics blocks and their composition into physics-encoded networks."""
