"""Signals: grids, layouts, synthesis, PRBS, guidelines and metrics."""
