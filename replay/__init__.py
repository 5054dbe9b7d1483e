"""replay: everything that reads a finished (or crashed) run: Rerun, metrics, reports."""
