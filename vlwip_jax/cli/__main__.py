"""``python -m vlwip_jax.cli``: the ``vlwip`` command."""

import sys

from vlwip_jax.cli import main

sys.exit(main())
