"""crident.solvers"""
