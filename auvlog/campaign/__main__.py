"""``python -m auvlog.campaign``: the child that runs one SIL run for a worker thread.

A Dask worker runs tasks in threads, and a SIL pair needs a main thread (the launcher
installs a SIGINT handler), so ``auvlog.campaign.worker.execute`` starts this child: it
reads the task as JSON on stdin and prints the result row as JSON on stdout.
"""

import sys

from auvlog.campaign.worker import child_main

sys.exit(child_main())
