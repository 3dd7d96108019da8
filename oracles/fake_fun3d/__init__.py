"""A fake FUN3D Python API, shipped for the coupled notebook (``notebooks/coupled.ipynb``).

``oracles/fake_fun3d`` is put on a served backend's ``PYTHONPATH`` so that it imports the
package :mod:`fun3d` below it as ``fun3d``: a copy of the test suite's fake
(``tests/fake_fun3d``, same calls, same records) with its module state in ``fun3d._state``
(the shipped copy has no import cycle). It is no part of the library's API.
"""
