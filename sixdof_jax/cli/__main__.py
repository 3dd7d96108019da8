import sys

from sixdof_jax.cli import main

sys.exit(main())
