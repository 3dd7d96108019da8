"""A fake FUN3D Python API, shipped for the coupled notebook (``notebooks/coupled.ipynb``).

``oracles/fake_fun3d`` is put on a served backend's ``PYTHONPATH`` so that it imports the
package :mod:`fun3d` below it as ``fun3d``; the test suite uses the same package
(``tests/fun3d_helpers.FAKE``). Its module state is in ``fun3d._state`` (no import cycle). It
is the project's one fake (FUN3D cannot be installed here) and no part of the library's API.
"""
