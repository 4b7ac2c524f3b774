"""Figures: single-rollout responses (the paper's Figs. 3-16) and sweep summaries."""
