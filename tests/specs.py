"""Design specs shared by the CLI tests (one copy of each)."""

PLANT_HEAD = """
[plant]
elements = [[[[1.0, 10.0, 0.0]], [[0.5, 5.0, 2.0]]], [[[-0.4, 8.0, 1.0]], [[1.2, 20.0, 0.0]]]]

[signal]
layout = "zippered"
channels = 2
Ns = 48
T = 2.0
ns = 6
na = 4
hf = 0.1
"""
"""A 2x2 plant and a small zippered signal (48 samples)."""

PLANT_Y = PLANT_HEAD + """free = "phases"

[objective]
kind = "crest-factor"
signals = ["y"]
aggregate = "max"

[[limits]]
kind = "move"
signal = "u"
max = 3.5

[[limits]]
kind = "amplitude"
signal = "y"
max_abs = [1.3, 0.75]

[[limits]]
kind = "move"
signal = "y"
max = 0.9

[solver]
name = "ipopt"
starts = 2
seed = 0
"""
"""min CF(y) with move and amplitude limits, ipopt, two starts."""

DESIGN_SPEC = PLANT_HEAD.replace("T = 2.0", "T = 0.7") + """free = "phases"

[objective]
kind = "crest-factor"
signals = ["y"]
aggregate = "max"

[solver]
name = "ipopt"
starts = 1
seed = 0
"""
"""min CF(y) of the 2x2 plant at T = 0.7, ipopt, one start: the design whose signals.csv the record tests read."""
