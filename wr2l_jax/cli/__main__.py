"""``python -m wr2l_jax.cli`` is ``wr2l``."""

import sys

from wr2l_jax.cli import main

sys.exit(main())
