"""The rigid-body core (paper section II): rotations, state, vehicle, model, equations of motion,
RK4 with frozen or re-evaluated aero, ``propagate`` and its events."""
