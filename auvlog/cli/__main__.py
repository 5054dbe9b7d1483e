"""``python -m auvlog.cli``: the ``auvlog`` command."""

import sys

from auvlog.cli import main

sys.exit(main())
