"""Reproductions of the thesis tables and figures, one module per table."""
