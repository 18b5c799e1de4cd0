"""``python -m vlwip_jax.cli``: the ``vlwip`` command."""

import sys

from vlwip_jax.cli import console_main

sys.exit(console_main())
