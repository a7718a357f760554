"""crident.formulations"""
