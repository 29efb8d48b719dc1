"""Evaluation sweeps, behaviour analysis, figures and videos of trained policies."""
