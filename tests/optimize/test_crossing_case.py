"""A crossing event from a case file's [target] table: read into the problem, and a malformed
one refused as a CaseError naming [target] and the accepted forms."""

import re
from importlib import resources

import pytest

from sixdof_jax.io.reader import CaseError
from sixdof_jax.optimize.casefile import load_target_case


def _case(tmp_path, at):
    text = (resources.files("sixdof_jax") / "data/cases/shell_155.toml").read_text()
    text += f'\n[[target.constraints]]\nquantity = "time_s"\nat = "{at}"\nlo = 1.0\n'
    p = tmp_path / "shell_crossing.toml"
    p.write_text(text)
    return p


def test_crossing_event_read_from_the_target_table(tmp_path):
    _, problem, method, _ = load_target_case(_case(tmp_path, "mach:1.0:down"))
    c = problem.constraints[-1]
    assert (c.quantity, c.at, c.lo, method) == ("time_s", "mach:1.0:down", 1.0, "lm")


@pytest.mark.parametrize("at", ["alt:5000", "alt:5k:down", "speed:300:up", "mach:1:left"])
def test_malformed_crossing_refused_naming_the_table(tmp_path, at):
    with pytest.raises(CaseError, match=re.escape("[target]") + ".*" + re.escape(repr(at))
                       + ".*'alt:<m>:<down|up>'"):
        load_target_case(_case(tmp_path, at))
