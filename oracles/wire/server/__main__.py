"""``python -m oracles.wire.server``: the server's command line (:mod:`oracles.wire.serve_cli`)."""

import sys

from oracles.wire.serve_cli import main

sys.exit(main())
