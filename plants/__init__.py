"""crident.plants"""
