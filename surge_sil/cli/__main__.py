"""``python -m surge_sil.cli``: the same as the ``surge-sil`` console script."""

import sys

from surge_sil.cli.main import main

sys.exit(main())
