"""Frequency responses from periodic data (thesis Chapter 3): the :class:`FrequencyResponse` object and the
ETFE (3.2).

``crident.frequency`` reads data and the signal layouts (:mod:`crident.signals`); it needs no solver.
"""

from crident.frequency.data import check_record
from crident.frequency.etfe import etfe, excitation
from crident.frequency.response import FrequencyResponse

__all__ = ["FrequencyResponse", "check_record", "etfe", "excitation"]
