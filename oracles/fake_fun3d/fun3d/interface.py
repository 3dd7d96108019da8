"""Fake ``fun3d.interface``: the BC 7011 plenum ratios."""

from ._state import CALLS, STATE


def bc_input_total_pressure_ratio(ibc, value):
    CALLS.append(("bc_input_total_pressure_ratio", (int(ibc), float(value))))
    STATE["PR"][int(ibc)] = float(value)


def bc_input_total_temperature_ratio(ibc, value):
    CALLS.append(("bc_input_total_temperature_ratio", (int(ibc), float(value))))
    STATE["TR"][int(ibc)] = float(value)
