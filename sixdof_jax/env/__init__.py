"""The environment (paper section III.A–B): planet shape, gravity and rotation; atmosphere;
wind; and the air data an aero model sees."""
